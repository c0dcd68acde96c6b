#include "g3ar/backbone/classical_backbone.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <tuple>
#include <unordered_map>
#include <unordered_set>

#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/stopwatch.h"

namespace g3ar {
namespace {

// Chunk pairs the graph never tried, with their number of common neighbours inside the chunk.
std::vector<std::pair<size_t, size_t>> NewPairs(const std::vector<image_t>& members, const ProximityGraph& graph,
                                                const std::unordered_set<uint64_t>& tried,
                                                const ClassicalBackboneOptions& options) {
  std::unordered_map<image_t, size_t> local;
  for (size_t k = 0; k < members.size(); ++k) local[members[k]] = k;
  std::vector<std::vector<size_t>> neighbours(members.size());
  for (size_t k = 0; k < members.size(); ++k) {
    for (uint32_t e : graph.IncidentEdges(members[k])) {
      const ProximityEdge& edge = graph.edges()[e];
      const image_t other = edge.image_id1 == members[k] ? edge.image_id2 : edge.image_id1;
      const auto it = local.find(other);
      if (it != local.end()) neighbours[k].push_back(it->second);
    }
  }
  std::map<std::pair<size_t, size_t>, int> common;
  for (size_t k = 0; k < members.size(); ++k) {
    const auto& n = neighbours[k];
    for (size_t a = 0; a < n.size(); ++a) {
      for (size_t b = a + 1; b < n.size(); ++b) ++common[{std::min(n[a], n[b]), std::max(n[a], n[b])}];
    }
  }
  std::vector<std::tuple<int, size_t, size_t>> ranked;
  for (const auto& [pair, count] : common) {
    if (count < options.min_common_neighbours) continue;
    if (tried.count(PairKey(members[pair.first], members[pair.second])) != 0) continue;
    ranked.emplace_back(count, pair.first, pair.second);
  }
  std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
    if (std::get<0>(a) != std::get<0>(b)) return std::get<0>(a) > std::get<0>(b);
    return std::tie(std::get<1>(a), std::get<2>(a)) < std::tie(std::get<1>(b), std::get<2>(b));
  });
  std::vector<int> used(members.size(), 0);
  std::vector<std::pair<size_t, size_t>> pairs;
  for (const auto& [count, a, b] : ranked) {
    if (used[a] >= options.max_new_pairs_per_image || used[b] >= options.max_new_pairs_per_image) continue;
    ++used[a];
    ++used[b];
    pairs.emplace_back(a, b);
  }
  return pairs;
}

// Connected components of the chunk's match graph (local indices), largest first.
std::vector<int> MatchComponents(size_t n, const std::vector<PairMatches>& pairs, size_t* num_components) {
  std::vector<std::vector<size_t>> adjacency(n);
  for (const PairMatches& pair : pairs) {
    adjacency[pair.image_id1].push_back(pair.image_id2);
    adjacency[pair.image_id2].push_back(pair.image_id1);
  }
  std::vector<int> label(n, -1);
  std::vector<size_t> sizes;
  for (size_t start = 0; start < n; ++start) {
    if (label[start] >= 0) continue;
    const int id = static_cast<int>(sizes.size());
    std::vector<size_t> stack = {start};
    label[start] = id;
    size_t size = 0;
    while (!stack.empty()) {
      const size_t k = stack.back();
      stack.pop_back();
      ++size;
      for (size_t other : adjacency[k]) {
        if (label[other] < 0) {
          label[other] = id;
          stack.push_back(other);
        }
      }
    }
    sizes.push_back(size);
  }
  // Relabel by size, largest first.
  std::vector<int> order(sizes.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return sizes[a] > sizes[b]; });
  std::vector<int> rank(sizes.size());
  for (size_t k = 0; k < order.size(); ++k) rank[order[k]] = static_cast<int>(k);
  for (int& l : label) l = rank[l];
  *num_components = sizes.size();
  return label;
}

// Pairs that would join the chunk's smaller match components to the largest one: for each image
// of a smaller component, the images of the largest that share the most neighbours with it in
// the whole graph (through images outside the chunk too), then the nearest by GPS.
std::vector<std::pair<size_t, size_t>> BridgePairs(const std::vector<image_t>& members, const std::vector<int>& component,
                                                   const ImageCollection& images, const ProximityGraph& graph,
                                                   const std::unordered_set<uint64_t>& tried, int per_image) {
  std::vector<std::pair<size_t, size_t>> out;
  const auto neighbours = [&](image_t image) {
    std::unordered_set<image_t> set;
    for (uint32_t e : graph.IncidentEdges(image)) {
      const ProximityEdge& edge = graph.edges()[e];
      set.insert(edge.image_id1 == image ? edge.image_id2 : edge.image_id1);
    }
    return set;
  };
  std::vector<std::unordered_set<image_t>> neighbour_sets(members.size());
  for (size_t k = 0; k < members.size(); ++k) neighbour_sets[k] = neighbours(members[k]);
  std::optional<EnuFrame> enu;
  for (image_t id : members) {
    if (const auto& gps = images.Image(id).gps) {
      enu.emplace(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
      break;
    }
  }
  const auto position = [&](size_t k) -> std::optional<Eigen::Vector3d> {
    const auto& gps = images.Image(members[k]).gps;
    if (!enu || !gps) return std::nullopt;
    return enu->EnuFromGeodetic(Eigen::Vector3d(gps->latitude, gps->longitude, gps->altitude));
  };
  for (size_t c = 0; c < members.size(); ++c) {
    if (component[c] == 0) continue;
    std::vector<std::tuple<int, double, size_t>> ranked;  // (-common neighbours, distance, image)
    const auto pc = position(c);
    for (size_t m = 0; m < members.size(); ++m) {
      if (component[m] != 0 || tried.count(PairKey(members[c], members[m])) != 0) continue;
      int common = 0;
      for (image_t n : neighbour_sets[c]) common += neighbour_sets[m].count(n) != 0 ? 1 : 0;
      const auto pm = position(m);
      const double distance = pc && pm ? (*pc - *pm).norm() : std::numeric_limits<double>::infinity();
      if (common == 0 && !std::isfinite(distance)) continue;
      ranked.emplace_back(-common, distance, m);
    }
    std::sort(ranked.begin(), ranked.end());
    for (size_t k = 0; k < ranked.size() && k < static_cast<size_t>(per_image); ++k) {
      out.emplace_back(std::min(c, std::get<2>(ranked[k])), std::max(c, std::get<2>(ranked[k])));
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace

void ClassicalBackboneOptions::Check() const {
  mapper.Check();
  verification.Check();
  G3AR_CHECK_ARG(default_focal_factor > 0, "default_focal_factor must be positive, got {}", default_focal_factor);
  G3AR_CHECK_ARG(min_common_neighbours >= 1, "min_common_neighbours must be >= 1, got {}", min_common_neighbours);
  G3AR_CHECK_ARG(max_new_pairs_per_image >= 0, "max_new_pairs_per_image must be >= 0");
  G3AR_CHECK_ARG(bridge_pairs_per_image >= 0, "bridge_pairs_per_image must be >= 0");
  G3AR_CHECK_ARG(weak_image_pairs >= 0, "weak_image_pairs must be >= 0, got {}", weak_image_pairs);
  G3AR_CHECK_ARG(weak_pair_min_inliers >= 8, "weak_pair_min_inliers must be >= 8 (a fundamental matrix), got {}",
                 weak_pair_min_inliers);
  G3AR_CHECK_ARG(confidence_error_px > 0, "confidence_error_px must be positive, got {}", confidence_error_px);
}

ClassicalBackbone::ClassicalBackbone(const FeatureStore& features, const Matcher& matcher,
                                     const GraphBuildResult& graph, ClassicalBackboneOptions options)
    : features_(features), matcher_(matcher), graph_(graph), options_(std::move(options)) {
  options_.Check();
  for (const PairAttempt& attempt : graph_.attempts) tried_pairs_.insert(PairKey(attempt.image_id1, attempt.image_id2));
  for (const ProximityEdge& edge : graph_.graph.edges()) tried_pairs_.insert(PairKey(edge.image_id1, edge.image_id2));
}

ChunkPrediction ClassicalBackbone::Predict(const ImageCollection& images, const Chunk& chunk) {
  const auto start = std::chrono::steady_clock::now();
  chunk.Check();
  ClassicalChunkReport report;
  report.chunk_id = chunk.chunk_id;
  const std::vector<image_t>& members = chunk.members;
  report.images = members.size();
  G3AR_CHECK_ARG(graph_.graph.NumImages() == images.NumImages(),
                 "the graph has {} images but the collection {}", graph_.graph.NumImages(), images.NumImages());

  // Features (keypoints; descriptors only for the pairs verified here).
  std::vector<ImageFeatures> features(members.size());
  for (size_t k = 0; k < members.size(); ++k) features[k] = features_.Get(images, members[k]);
  report.seconds_features = SecondsSince(start);

  // Cameras: one per (size, prior).
  std::vector<MapperCamera> cameras;
  std::vector<MapperImage> mapper_images(members.size());
  std::map<std::tuple<int, int, long, long, long>, uint32_t> camera_of_key;
  for (size_t k = 0; k < members.size(); ++k) {
    const ImageFeatures& f = features[k];
    FocalSource source = FocalSource::kDefault;
    const Camera camera =
        CameraFromPrior(images.Image(members[k]).intrinsics, f.width, f.height, options_.default_focal_factor, &source);
    const auto key = std::make_tuple(f.width, f.height, std::lround(camera.fx * 100), std::lround(camera.cx * 100),
                                     std::lround(camera.cy * 100));
    const auto [it, inserted] = camera_of_key.emplace(key, static_cast<uint32_t>(cameras.size()));
    if (inserted) {
      cameras.push_back({camera, source != FocalSource::kDefault});
      report.focal_sources.push_back(source);
    }
    mapper_images[k].camera = it->second;
    mapper_images[k].keypoints.resize(f.size());
    for (size_t p = 0; p < f.size(); ++p) mapper_images[k].keypoints[p] = f.keypoints.row(p).transpose().cast<double>();
  }

  // Matches: the graph's inliers, plus pairs verified here.
  std::vector<PairMatches> pairs;
  for (size_t a = 0; a < members.size(); ++a) {
    for (size_t b = a + 1; b < members.size(); ++b) {
      const auto it = graph_.inlier_matches.find(PairKey(members[a], members[b]));
      if (it == graph_.inlier_matches.end() || it->second.empty()) continue;
      PairMatches pair{static_cast<image_t>(a), static_cast<image_t>(b), it->second};
      if (members[a] > members[b]) {  // stored with the smaller image id first
        for (auto& [first, second] : pair.matches) std::swap(first, second);
      }
      pairs.push_back(std::move(pair));
    }
  }
  report.graph_pairs = pairs.size();
  const auto verify_start = std::chrono::steady_clock::now();
  if (options_.verify_new_pairs && options_.max_new_pairs_per_image > 0) {
    for (const auto& [a, b] : NewPairs(members, graph_.graph, tried_pairs_, options_)) {
      ++report.new_pairs_tried;
      VerificationResult result = VerifyPair(features[a], features[b], matcher_, options_.verification);
      if (!result.verified) continue;
      ++report.new_pairs_verified;
      pairs.push_back({static_cast<image_t>(a), static_cast<image_t>(b), std::move(result.inliers)});
    }
  }
  // Weakly tied images: the graph's rejected pairs with many inliers, strongest first.
  if (options_.weak_image_pairs > 0) {
    std::vector<int> tied(members.size(), 0);
    std::unordered_set<uint64_t> have;
    for (const PairMatches& pair : pairs) {
      ++tied[pair.image_id1];
      ++tied[pair.image_id2];
      have.insert(PairKey(members[pair.image_id1], members[pair.image_id2]));
    }
    std::unordered_map<image_t, size_t> local;
    for (size_t k = 0; k < members.size(); ++k) local[members[k]] = k;
    std::vector<std::tuple<uint32_t, size_t, size_t>> weak;  // (inliers, a, b)
    for (const PairAttempt& attempt : graph_.attempts) {
      if (attempt.num_inliers < static_cast<uint32_t>(options_.weak_pair_min_inliers)) continue;
      const auto a = local.find(attempt.image_id1), b = local.find(attempt.image_id2);
      if (a == local.end() || b == local.end()) continue;
      if (tied[a->second] >= options_.weak_image_pairs && tied[b->second] >= options_.weak_image_pairs) continue;
      if (!have.insert(PairKey(attempt.image_id1, attempt.image_id2)).second) continue;
      weak.emplace_back(attempt.num_inliers, std::min(a->second, b->second), std::max(a->second, b->second));
    }
    std::sort(weak.begin(), weak.end(), std::greater<>());
    for (const auto& [inliers, a, b] : weak) {
      if (tied[a] >= options_.weak_image_pairs && tied[b] >= options_.weak_image_pairs) continue;
      ++report.new_pairs_tried;
      VerificationResult result = VerifyPair(features[a], features[b], matcher_, options_.verification);
      if (result.inliers.size() < static_cast<size_t>(options_.weak_pair_min_inliers)) continue;
      ++report.new_pairs_verified;
      ++report.weak_pairs;
      ++tied[a];
      ++tied[b];
      pairs.push_back({static_cast<image_t>(a), static_cast<image_t>(b), std::move(result.inliers)});
    }
  }
  // Images that no match ties to the largest group (a chunk's partition need not be connected
  // inside the chunk): verify pairs that would bridge them, once.
  if (options_.bridge_pairs_per_image > 0) {
    size_t num_components = 0;
    const std::vector<int> component = MatchComponents(members.size(), pairs, &num_components);
    if (num_components > 1) {
      std::unordered_set<uint64_t> tried = tried_pairs_;
      for (const PairMatches& pair : pairs) tried.insert(PairKey(members[pair.image_id1], members[pair.image_id2]));
      for (const auto& [a, b] :
           BridgePairs(members, component, images, graph_.graph, tried, options_.bridge_pairs_per_image)) {
        ++report.new_pairs_tried;
        VerificationResult result = VerifyPair(features[a], features[b], matcher_, options_.verification);
        if (!result.verified) continue;
        ++report.new_pairs_verified;
        ++report.bridge_pairs;
        pairs.push_back({static_cast<image_t>(a), static_cast<image_t>(b), std::move(result.inliers)});
      }
      report.match_components = num_components;
    }
  }
  report.seconds_verification = SecondsSince(verify_start);
  for (ImageFeatures& f : features) f.descriptors.resize(0, 0);

  const auto map_start = std::chrono::steady_clock::now();
  MapperResult mapped;
  try {
    mapped = ReconstructIncrementally(mapper_images, cameras, pairs, options_.mapper);
  } catch (const std::runtime_error& error) {
    last_report_ = report;
    G3AR_THROW_RUNTIME("classical backbone, chunk {} ({} images, {} matched pairs): {}", chunk.chunk_id,
                       members.size(), pairs.size(), error.what());
  }
  report.seconds_mapping = SecondsSince(map_start);
  LogDebug("classical: chunk {}: initialisation {:.2f} s, registration {:.2f} s, bundle adjustment {:.2f} s ({} global, "
           "{} local)",
           chunk.chunk_id, mapped.seconds_initialization, mapped.seconds_registration, mapped.seconds_bundle_adjustment,
           mapped.global_adjustments, mapped.local_adjustments);

  // Chunk units: the median depth of the samples is 1.
  std::vector<double> depths;
  for (const MapperPoint& point : mapped.points) {
    for (const TrackElement& element : point.observations) {
      depths.push_back((mapped.cam_from_world[element.image_id] * point.position).z());
    }
  }
  double scale = 1;
  if (!depths.empty()) {
    std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
    if (depths[depths.size() / 2] > 0) scale = 1.0 / depths[depths.size() / 2];
  }

  ChunkPrediction prediction;
  prediction.chunk_id = chunk.chunk_id;
  prediction.backbone = Name();
  prediction.scale_kind = ScaleKind::kRelative;
  prediction.confidence_kind = ConfidenceKind::kClassical;
  prediction.pixel_convention = PixelConvention::kIntegerCenters;
  for (const ImageFeatures& f : features) {
    prediction.width = std::max(prediction.width, f.width);
    prediction.height = std::max(prediction.height, f.height);
  }
  prediction.images.resize(members.size());
  for (size_t k = 0; k < members.size(); ++k) {
    ImagePrediction& image = prediction.images[k];
    image.image_id = members[k];
    image.registered = mapped.registered[k];
    const Camera& camera = mapped.cameras[mapper_images[k].camera];
    image.K = camera.K();
    image.to_original.original_width = features[k].width;
    image.to_original.original_height = features[k].height;
    image.cam_from_chunk = mapped.cam_from_world[k];
    image.cam_from_chunk.translation *= scale;
  }
  for (const MapperPoint& point : mapped.points) {
    const double length_factor = 1.0 - 1.0 / static_cast<double>(point.observations.size());
    for (size_t o = 0; o < point.observations.size(); ++o) {
      const TrackElement& element = point.observations[o];
      ImagePrediction& image = prediction.images[element.image_id];
      const Eigen::Vector3d in_cam = mapped.cam_from_world[element.image_id] * point.position;
      const Eigen::Vector3d pixel = image.K * (in_cam / in_cam.z());  // pinhole: PointInChunk is exact
      const double e = point.errors_px[o] / options_.confidence_error_px;
      KeypointSample sample;
      sample.keypoint_id = element.keypoint;
      sample.u = pixel.x();
      sample.v = pixel.y();
      sample.depth = in_cam.z() * scale;
      sample.confidence = static_cast<float>(std::clamp(length_factor * std::exp(-0.5 * e * e), 0.0, 1.0));
      image.keypoints.push_back(sample);
      ++report.observations;
    }
  }
  report.registered = prediction.NumRegistered();
  report.tracks = mapped.num_tracks;
  report.points = mapped.points.size();
  report.mean_reprojection_error_px = mapped.mean_reprojection_error_px;
  report.cameras = mapped.cameras;
  report.seconds_total = SecondsSince(start);
  last_report_ = report;
  LogDebug("classical: chunk {}: {}/{} registered, {} points, {:.2f} px, {:.1f} s", chunk.chunk_id, report.registered,
           report.images, report.points, report.mean_reprojection_error_px, report.seconds_total);
  prediction.Check();
  return prediction;
}

}  // namespace g3ar
