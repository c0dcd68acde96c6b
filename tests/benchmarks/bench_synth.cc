// Synthetic survey benchmark: scene generation and render time per image for each preset, and
// the resulting estimate for a whole dataset on this machine's cores.
//   g3ar_bench_synth [--images N]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>

#include "g3ar/synth/survey.h"

using namespace g3ar;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  int sample = 12;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--images") == 0) sample = std::max(1, std::atoi(argv[i + 1]));
  }
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  for (const std::string& preset : SurveyOptions::PresetNames()) {
    const auto start = Clock::now();
    const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset(preset, 1));
    const double make_s = std::chrono::duration<double>(Clock::now() - start).count();
    const size_t n = survey.images().size();
    const auto render_start = Clock::now();
    for (int k = 0; k < sample; ++k) survey.Render((k * 7919) % n);
    const double per_image = std::chrono::duration<double>(Clock::now() - render_start).count() / sample;
    std::printf("%-6s %5zu images %6zu triangles: scene + plans %.2f s, render %.3f s/image (1 core, "
                "%dx%d, %dx supersampling) -> about %.0f s for the dataset on %u cores\n",
                preset.c_str(), n, survey.scene().triangles().size(), make_s, per_image,
                survey.camera().width, survey.camera().height, survey.options().render.supersampling,
                make_s + per_image * n / cores, cores);
  }
  return 0;
}
