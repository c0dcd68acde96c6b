// merge/merge.json: everything of a MergeResult but the reconstruction (which is
// merge/reconstruction.g3r), so a reused merge stage and the report read the same facts.
#pragma once

#include <filesystem>

#include "g3ar/merge/streaming_merge.h"

namespace g3ar {

void WriteMergeReport(const std::filesystem::path& path, const MergeResult& merge);
// Fills every field of `merge` but the reconstruction.
void ReadMergeReport(const std::filesystem::path& path, MergeResult* merge);

}  // namespace g3ar
