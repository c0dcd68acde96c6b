// Backbones by name: a spec "kind" or "kind:argument" (BackboneStageOptions::spec) names a
// registered factory that builds one backbone instance per worker. `classical` is registered
// here; the pipeline adds `simulated` (synth/), the g3ar_torch library `torchscript`
// (RegisterTorchScriptBackbone), and the Python bindings take Python classes directly.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/features/matcher.h"
#include "g3ar/graph/graph_builder.h"

namespace g3ar {

struct BackboneStageOptions {
  // Which backbone predicts the chunks:
  //   classical                chunk-local incremental SfM on the CPU (no weights)
  //   simulated[:FAMILY]       a synthetic dataset's simulator (FAMILY: vggt | pi3 | da3 | exact;
  //                            default pi3); needs DATASET/gt/survey.json from `g3ar synth`
  //   torchscript:FILE         an exported TorchScript model (a build with libtorch)
  //   python:MODULE.CLASS      a Python class (`python -m g3ar` and g3ar.Pipeline only)
  std::string spec = "classical";
  // Chunks predicted at once: classical, one per worker thread (-1: one per core); others, one
  // backbone instance per worker (devices).
  int num_workers = -1;
  std::string device = "cpu";  // torchscript: cpu | cuda | cuda:N
  ClassicalBackboneOptions classical;  // the classical backbone (chunk-local SfM)
  ChunkSchedulerOptions scheduler;     // retries, timeouts and order of the chunks over the workers
  uint64_t simulated_seed = 0;  // noise seed of the simulated backbone
  // Rescue: once every planned chunk is predicted, the images no prediction registered (their
  // chunk failed, or the backbone left them out) are predicted again in rescue chunks, each with
  // up to rescue_anchors registered neighbours per image (graph edges, then sub-threshold pairs,
  // then GPS), so the merge can align them (chunking/rescue.h, PlanRescueChunks). Images of a proximity
  // graph component smaller than rescue_min_component count as lost too (while a larger
  // component exists): their own chunk would place them in a frame of their own, aligned to
  // nothing. 1 turns that off. Each rescue chunk also takes up to rescue_context registered graph
  // neighbours of its anchors (strongest edges first): chunk-local structure from motion needs a
  // pair with parallax to start from, which three anchors around a lost image seldom give, and
  // the alignment gains shared images.
  bool rescue = true;
  int rescue_anchors = 3;        // registered neighbours per lost image in its rescue chunk
  int rescue_min_component = 2;  // smaller graph components count as lost (1: off)
  int rescue_context = 8;        // more registered neighbours of the anchors per rescue chunk
  // The spec's kind: the text before the first ':' ("classical", "simulated", ...).
  std::string Kind() const;
  // The text after the first ':' (empty when none).
  std::string Argument() const;
  void Check() const;
};

// What a backbone factory gets to build one backbone instance (one per worker).
struct BackboneContext {
  const BackboneStageOptions& options;
  const std::filesystem::path& dataset;
  const ImageCollection& images;
  const FeatureStore& features;
  const Matcher& matcher;
  const GraphBuildResult& graph;
  size_t worker = 0;
};
using BackboneFactory = std::function<std::unique_ptr<Backbone>(const std::string& argument,
                                                                const BackboneContext& context)>;

// Makes `kind` a backbone spec; a kind registered twice is replaced.
void RegisterBackbone(const std::string& kind, BackboneFactory factory);
std::vector<std::string> RegisteredBackbones();

// Checks, before any work, that MakeBackbones can make `options.spec`: its kind is registered
// (python: the front door that attaches Python classes checks those) and a torchscript model
// file exists. Throws std::invalid_argument naming the known kinds otherwise.
void CheckBackboneSpec(const BackboneStageOptions& options);
// `count` backbones of context.options.spec, one per worker (context.worker is set for each).
// Throws std::invalid_argument when the spec's kind is not registered, naming the known ones.
std::vector<std::unique_ptr<Backbone>> MakeBackbones(const BackboneContext& context, size_t count);

}  // namespace g3ar
