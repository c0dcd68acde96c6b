// The options that decide one stage's result, as JSON (the part of a stage's fingerprint that
// comes from the options). Thread counts and worker counts are left out: they change how fast a
// stage runs, not what it produces.
#pragma once

#include <string>

#include "g3ar/pipeline/pipeline_options.h"
#include "g3ar/pipeline/workspace.h"

namespace g3ar {

std::string StageOptionsJson(const PipelineOptions& options, Stage stage);

}  // namespace g3ar
