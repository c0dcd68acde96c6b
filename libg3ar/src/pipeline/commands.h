// The g3ar command's subcommands that are more than a Pipeline call, and what the command prints
// (command_line.cc parses the arguments; CLI11 stays out of this file).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "g3ar/core/version.h"
#include "g3ar/pipeline/command_line.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/synth/survey.h"

namespace g3ar {

// Backbones from the hooks for specs the library does not build (Python classes).
// The Python backbones of a python:MODULE.CLASS spec, made by the Python front door's hook (none
// for other specs); throws when the native g3ar is given one, or the class cannot be made.
std::vector<Backbone*> PythonBackbones(const BackboneStageOptions& backbone, const CommandLineHooks& hooks);
void AttachBackbones(Pipeline* pipeline, const CommandLineHooks& hooks);

void PrintInference(const InferenceSummary& summary);
void PrintEvaluation(const EvaluationResult& result);
// The stages this object ran or loaded, with time and memory; the merge's counts when given.
void PrintSummary(Pipeline& pipeline, const MergeResult* merge, double seconds);

// `g3ar synth`, `g3ar info [WS]`, `g3ar report WS ...`; each returns the exit code.
int Synth(const std::string& preset, uint64_t seed, const std::filesystem::path& out,
          const DatasetWriteOptions& write);
int Info(const std::filesystem::path& workspace);
int RunReport(const std::vector<std::string>& args, const CommandLineHooks& hooks);

}  // namespace g3ar
