// Optional global refinement of the chunk poses, the paper's "Levenberg-Marquardt over all
// neighbouring-chunk alignments" ablation (docs/merge.md: an option, off by default; G3AR's default
// composes along the spanning tree only). A Sim(3) pose graph: one node world_from_chunk per
// placed chunk, one edge per measured parent_from_child (the tree's alignments and the loop
// edges, i.e. every other adjacent chunk pair that aligned), solved by Levenberg-Marquardt with
// each component's reference chunk held fixed.
//
// The residual of an edge is the error transform E = measured^-1 * world_from_parent^-1 *
// world_from_child (identity when consistent), as 7 numbers: log(scale of E), its rotation
// vector, and its translation in units of the child chunk's extent; robust (Huber) on the whole.
#pragma once

#include <cstdint>
#include <vector>

#include "g3ar/core/sim3.h"

namespace g3ar {

struct PoseGraphOptions {
  bool enabled = false;      // the pipeline's merge estimates loop edges and refines when set
  int max_iterations = 50;   // Levenberg-Marquardt iterations
  double huber = 0.05;       // Huber threshold on the residual norm (0: plain least squares)
  double rotation_weight = 1.0;     // per radian
  double translation_weight = 1.0;  // per child-extent unit
  double scale_weight = 1.0;        // per unit of log scale
  void Check() const;
};

struct PoseGraphEdge {
  uint32_t parent = 0, child = 0;  // node indices
  Sim3d parent_from_child;         // measured
  double child_extent = 1.0;       // the child frame's length unit for the translation residual
  double weight = 1.0;             // scales the edge's residuals
};

struct PoseGraphSummary {
  size_t nodes = 0, fixed_nodes = 0, edges = 0;
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;  // Ceres' cost (half the sum of squared, robustified)
  bool converged = false;
};

// Refines `world_from_node` in place. Nodes with `fixed[i]` keep their pose; a node that no
// edge touches keeps it too. Throws std::invalid_argument on out-of-range indices, sizes that
// do not match, or non-finite inputs.
PoseGraphSummary RefinePoseGraph(const std::vector<PoseGraphEdge>& edges, const std::vector<uint8_t>& fixed,
                                 std::vector<Sim3d>* world_from_node, const PoseGraphOptions& options = {});

}  // namespace g3ar
