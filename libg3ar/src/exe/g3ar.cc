// The g3ar command. This version carries `synth` and `info`; the pipeline's subcommands (run,
// graph, chunk, infer, merge, export, eval, report) arrive with the pipeline.
//   g3ar synth --preset tiny|small|city|large [--seed N] --out DATASET [--depth] [--threads N]
//   g3ar info
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "g3ar/core/logging.h"
#include "g3ar/synth/survey.h"

namespace {

constexpr const char* kUsage =
    "usage: g3ar <command> [options]\n"
    "commands:\n"
    "  synth --preset tiny|small|city|large [--seed N] --out DATASET [--depth] [--threads N]\n"
    "        [--jpeg-quality Q] [--point-spacing M]\n"
    "        render a synthetic multi-flight survey with ground truth into DATASET\n"
    "  info  print the version and the synthetic presets\n";

[[noreturn]] void Fail(const std::string& message) {
  std::fprintf(stderr, "g3ar: error: %s\n", message.c_str());
  std::exit(2);
}

int Synth(const std::vector<std::string>& args) {
  std::string preset, out;
  uint64_t seed = 0;
  g3ar::DatasetWriteOptions write;
  for (size_t i = 0; i < args.size(); ++i) {
    const auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) Fail(args[i] + " needs a value");
      return args[++i];
    };
    try {
      if (args[i] == "--preset") {
        preset = value();
      } else if (args[i] == "--seed") {
        seed = std::stoull(value());
      } else if (args[i] == "--out") {
        out = value();
      } else if (args[i] == "--depth") {
        write.depth_maps = true;
      } else if (args[i] == "--threads") {
        write.num_threads = std::stoi(value());
      } else if (args[i] == "--jpeg-quality") {
        write.jpeg_quality = std::stoi(value());
      } else if (args[i] == "--point-spacing") {
        write.point_spacing = std::stod(value());
      } else {
        Fail("synth: unknown option '" + args[i] + "'\n" + kUsage);
      }
    } catch (const std::logic_error&) {
      Fail("synth: bad value for " + args[i]);
    }
  }
  if (preset.empty()) Fail("synth: --preset is required (tiny | small | city | large)");
  if (out.empty()) Fail("synth: --out DATASET is required");
  const auto start = std::chrono::steady_clock::now();
  const g3ar::SyntheticSurvey survey =
      g3ar::SyntheticSurvey::Make(g3ar::SurveyOptions::Preset(preset, seed));
  const size_t written = survey.WriteDataset(out, write);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("synth: %zu images, %zu flights, %zu scene triangles -> %s (%.1f s)\n", written,
              survey.options().flights.size(), survey.scene().triangles().size(), out.c_str(), seconds);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fputs(kUsage, stderr);
    return 2;
  }
  const std::string command = argv[1];
  const std::vector<std::string> args(argv + 2, argv + argc);
  try {
    if (command == "synth") return Synth(args);
    if (command == "info") {
      std::printf("g3ar 0.1.0\nsynthetic presets:");
      for (const std::string& name : g3ar::SurveyOptions::PresetNames()) {
        const g3ar::SurveyOptions options = g3ar::SurveyOptions::Preset(name);
        const g3ar::SyntheticSurvey survey = g3ar::SyntheticSurvey::Make(options);
        std::printf("\n  %-6s %5zu images, %zu flights, %zu triangles", name.c_str(),
                    survey.images().size(), options.flights.size(), survey.scene().triangles().size());
      }
      std::printf("\n");
      return 0;
    }
    if (command == "-h" || command == "--help" || command == "help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    Fail("unknown command '" + command + "'\n" + kUsage);
  } catch (const std::exception& error) {
    Fail(error.what());
  }
}
