#include "g3ar/features/feature_store.h"
#include "g3ar/features/matcher.h"
#include "g3ar/features/matcher_registry.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/retrieval/retriever.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

using IndexPairs = Eigen::Matrix<int64_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// (M, 2) keypoint index pairs from Python, checked against the two images' keypoint counts.
std::vector<FeatureMatch> MatchesFromPairs(const IndexPairs& pairs, const ImageFeatures& first,
                                           const ImageFeatures& second, const std::string& key) {
  G3AR_CHECK_ARG(pairs.rows() == 0 || pairs.cols() == 2, "matcher '{}': match() must return (M, 2) index pairs, got "
                 "{} columns", key, pairs.cols());
  std::vector<FeatureMatch> matches(static_cast<size_t>(pairs.rows()));
  for (Eigen::Index k = 0; k < pairs.rows(); ++k) {
    const int64_t a = pairs(k, 0), b = pairs(k, 1);
    G3AR_CHECK_ARG(a >= 0 && a < static_cast<int64_t>(first.size()) && b >= 0 && b < static_cast<int64_t>(second.size()),
                   "matcher '{}': match ({}, {}) is outside the images' {} and {} keypoints", key, a, b, first.size(),
                   second.size());
    matches[static_cast<size_t>(k)] = {static_cast<uint32_t>(a), static_cast<uint32_t>(b), 0.0f};
  }
  return matches;
}

// Lets a Python class implement Matcher: key(), extract(path) -> ImageFeatures, match(first,
// second) -> (M, 2) index pairs, and optionally calibrated_min_weight(), turns_images() and
// extract_turned(path, turn_deg). Calls from the graph stage's threads take the GIL (torch
// releases it inside its kernels).
class PyMatcher : public Matcher {
 public:
  using Matcher::Matcher;
  double CalibratedMinWeight() const override {
    PYBIND11_OVERRIDE_NAME(double, Matcher, "calibrated_min_weight", CalibratedMinWeight);
  }
  std::string Key() const override { PYBIND11_OVERRIDE_PURE_NAME(std::string, Matcher, "key", Key); }
  ImageFeatures Extract(const std::filesystem::path& image_path) const override {
    PYBIND11_OVERRIDE_PURE_NAME(ImageFeatures, Matcher, "extract", Extract, image_path.string());
  }
  bool TurnsImages() const override { PYBIND11_OVERRIDE_NAME(bool, Matcher, "turns_images", TurnsImages); }
  ImageFeatures ExtractTurned(const std::filesystem::path& image_path, double turn_deg) const override {
    PYBIND11_OVERRIDE_NAME(ImageFeatures, Matcher, "extract_turned", ExtractTurned, image_path.string(), turn_deg);
  }
  std::vector<FeatureMatch> Match(const ImageFeatures& first, const ImageFeatures& second) const override {
    py::gil_scoped_acquire gil;
    const py::function override = py::get_override(static_cast<const Matcher*>(this), "match");
    G3AR_CHECK_ARG(static_cast<bool>(override), "a Python Matcher must implement match(first, second)");
    const py::object pairs = override(&first, &second);
    return MatchesFromPairs(pairs.cast<IndexPairs>(), first, second, Key());
  }
};

// A matcher a Python factory made: holds the Python object (so the Python half lives as long as
// the C++ side uses it) and forwards to it; released with the GIL.
class HeldPythonMatcher : public Matcher {
 public:
  explicit HeldPythonMatcher(py::object object) : object_(std::move(object)), matcher_(object_.cast<const Matcher*>()) {}
  ~HeldPythonMatcher() override {
    py::gil_scoped_acquire gil;
    object_ = py::object();
  }
  double CalibratedMinWeight() const override { return matcher_->CalibratedMinWeight(); }
  std::string Key() const override { return matcher_->Key(); }
  ImageFeatures Extract(const std::filesystem::path& image_path) const override { return matcher_->Extract(image_path); }
  bool TurnsImages() const override { return matcher_->TurnsImages(); }
  ImageFeatures ExtractTurned(const std::filesystem::path& image_path, double turn_deg) const override {
    return matcher_->ExtractTurned(image_path, turn_deg);
  }
  std::vector<FeatureMatch> Match(const ImageFeatures& first, const ImageFeatures& second) const override {
    return matcher_->Match(first, second);
  }
  std::vector<FeatureMatch> MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                        const GuidedMatchingPrior& prior) const override {
    return matcher_->MatchGuided(first, second, prior);
  }
  const py::object& object() const { return object_; }

 private:
  py::object object_;
  const Matcher* matcher_;
};

}  // namespace

void BindFeatures(py::module_& m) {
  py::class_<ImageFeatures>(m, "ImageFeatures")
      .def(py::init<>())
      .def_readwrite("width", &ImageFeatures::width)
      .def_readwrite("height", &ImageFeatures::height)
      .def_readwrite("keypoints", &ImageFeatures::keypoints, "(N, 2) float32, original pixels")
      .def_readwrite("scales", &ImageFeatures::scales)
      .def_readwrite("descriptors", &ImageFeatures::descriptors, "(N, D) float32, unit rows")
      .def_readwrite("turn_deg", &ImageFeatures::turn_deg,
                     "degrees the image was turned (clockwise) before detection; keypoints stay in original pixels")
      .def("__len__", &ImageFeatures::size);
  py::class_<FeatureMatch>(m, "FeatureMatch")
      .def_readonly("index1", &FeatureMatch::index1)
      .def_readonly("index2", &FeatureMatch::index2)
      .def_readonly("distance", &FeatureMatch::distance);
  py::class_<SiftMatcherOptions> options(m, "SiftMatcherOptions");
  options.def(py::init<>())
      .def_readwrite("max_image_size", &SiftMatcherOptions::max_image_size)
      .def_readwrite("max_features", &SiftMatcherOptions::max_features)
      .def_readwrite("contrast_threshold", &SiftMatcherOptions::contrast_threshold)
      .def_readwrite("ratio", &SiftMatcherOptions::ratio)
      .def_readwrite("guided_ratio", &SiftMatcherOptions::guided_ratio)
      .def_readwrite("mutual", &SiftMatcherOptions::mutual)
      .def_readwrite("root_sift", &SiftMatcherOptions::root_sift)
      .def_readwrite("first_octave", &SiftMatcherOptions::first_octave,
                     "-1 (OpenCV doubles the image first) or 0 (the image's own resolution, faster)")
      .def_readwrite("coarsest_levels", &SiftMatcherOptions::coarsest_levels,
                     "keep whole scale levels from the coarsest down (COLMAP's rule), not the strongest responses")
      .def_readwrite("reduced_decode", &SiftMatcherOptions::reduced_decode,
                     "decode a JPEG at 1/2, 1/4 or 1/8 (libjpeg's DCT scaling) when the detector runs at or below it");
  MakeDataclass(options);
  m.attr("PAPER_MIN_WEIGHT") = kPaperMinWeight;
  m.attr("SIFT_MIN_WEIGHT") = kSiftMinWeight;
  m.attr("SIFT_CALIBRATION_FEATURES") = kSiftCalibrationFeatures;
  py::class_<Matcher, PyMatcher>(
      m, "Matcher",
      "Local features and their matching. Subclass it in Python with key() -> str, extract(path) -> "
      "ImageFeatures (keypoints in original pixels, unit-norm descriptors) and match(first, second) -> (M, 2) "
      "index pairs, and optionally calibrated_min_weight() -> tau; register a factory with register_matcher.")
      .def(py::init<>())
      .def("calibrated_min_weight", &Matcher::CalibratedMinWeight,
           "tau at which this matcher's w_ij separates overlapping from non-overlapping views")
      .def("key", &Matcher::Key)
      .def("extract", [](const Matcher& matcher, const std::filesystem::path& path) { return matcher.Extract(path); },
           py::arg("image_path"))
      .def("turns_images", &Matcher::TurnsImages,
           "whether the feature store should turn each image by its heading first (extract_turned)")
      .def("extract_turned",
           [](const Matcher& matcher, const std::filesystem::path& path, double turn_deg) {
             return matcher.ExtractTurned(path, turn_deg);
           },
           py::arg("image_path"), py::arg("turn_deg"),
           "features of the image turned clockwise by turn_deg first (keypoints in original pixels, turn_deg set)")
      .def("match",
           [](const Matcher& matcher, const ImageFeatures& a, const ImageFeatures& b) {
             const std::vector<FeatureMatch> matches = matcher.Match(a, b);
             IndexPairs pairs(static_cast<Eigen::Index>(matches.size()), 2);
             for (size_t k = 0; k < matches.size(); ++k) pairs.row(static_cast<Eigen::Index>(k)) << matches[k].index1, matches[k].index2;
             return pairs;
           },
           py::arg("first"), py::arg("second"), "(M, 2) keypoint index pairs");
  py::class_<MatcherStageOptions> matcher_options(m, "MatcherStageOptions");
  matcher_options.def(py::init<>())
      .def_readwrite("name", &MatcherStageOptions::name, "sift | aliked-lightglue | disk-lightglue | xfeat-lighterglue")
      .def_readwrite("max_keypoints", &MatcherStageOptions::max_keypoints)
      .def_readwrite("max_image_size", &MatcherStageOptions::max_image_size)
      .def_readwrite("device", &MatcherStageOptions::device)
      .def_readwrite("half", &MatcherStageOptions::half)
      .def_readwrite("turn_images", &MatcherStageOptions::turn_images,
                     "learned matchers: turn each image by its heading (metadata yaw) before detection")
      .def("check", &MatcherStageOptions::Check);
  MakeDataclass(matcher_options);
  m.def(
      "register_matcher",
      [](const std::string& name, py::function factory) {
        // Kept for the life of the process (the registry outlives the interpreter's objects).
        auto* held = new py::function(std::move(factory));
        RegisterMatcher(name, [held, name](const MatcherStageOptions& options) -> std::shared_ptr<const Matcher> {
          py::gil_scoped_acquire gil;
          py::object made = (*held)(options);
          G3AR_CHECK_ARG(py::isinstance<Matcher>(made), "matcher '{}': the factory made a {}, not a g3ar.Matcher",
                         name, py::str(py::type::of(made).attr("__name__")).cast<std::string>());
          return std::make_shared<HeldPythonMatcher>(std::move(made));
        });
      },
      py::arg("name"), py::arg("factory"),
      "Makes options.matcher.name = name build factory(MatcherStageOptions) -> Matcher in this process.");
  m.def("registered_matchers", &RegisteredMatchers);
  m.def("known_matcher_names", &KnownMatcherNames);
  m.def(
      "make_matcher",
      [](const MatcherStageOptions& options, const SiftMatcherOptions& sift) -> py::object {
        const std::shared_ptr<const Matcher> made = MakeMatcher(options, sift);
        if (const auto* held = dynamic_cast<const HeldPythonMatcher*>(made.get())) return held->object();
        return py::cast(SiftMatcher(sift));  // the only one built in
      },
      py::arg("options"), py::arg_v("sift", SiftMatcherOptions(), "SiftMatcherOptions()"),
      "The matcher options.name names (a SiftMatcher with `sift`, or the registered learned one's object).");
  py::class_<SiftMatcher, Matcher>(m, "SiftMatcher", "OpenCV SIFT with RootSIFT, ratio and mutual tests.")
      .def(py::init<const SiftMatcherOptions&>(), py::arg_v("options", SiftMatcherOptions(), "SiftMatcherOptions()"))
      .def("extract", &SiftMatcher::Extract, py::arg("image_path"), py::call_guard<py::gil_scoped_release>())
      .def("match",
           [](const SiftMatcher& matcher, const ImageFeatures& a, const ImageFeatures& b) {
             std::vector<FeatureMatch> matches;
             {
               py::gil_scoped_release release;
               matches = matcher.Match(a, b);
             }
             Eigen::Matrix<uint32_t, Eigen::Dynamic, 2, Eigen::RowMajor> pairs(matches.size(), 2);
             for (size_t k = 0; k < matches.size(); ++k) pairs.row(k) << matches[k].index1, matches[k].index2;
             return pairs;
           },
           py::arg("first"), py::arg("second"), "(M, 2) keypoint index pairs");
  py::class_<FeatureStore>(m, "FeatureStore", "Features on disk keyed by image and matcher settings.")
      .def(py::init<std::filesystem::path, const Matcher&>(), py::arg("root"), py::arg("matcher"), py::keep_alive<1, 3>())
      .def("get", &FeatureStore::Get, py::arg("images"), py::arg("image_id"), py::call_guard<py::gil_scoped_release>())
      .def("extract_all", &FeatureStore::ExtractAll, py::arg("images"), py::arg("num_threads") = -1,
           py::call_guard<py::gil_scoped_release>())
      .def("put", &FeatureStore::Put, py::arg("images"), py::arg("image_id"), py::arg("features"),
           "Store features made elsewhere for an image, so get() returns them instead of extracting "
           "(ValueError on mismatched rows, non-finite keypoints or descriptors not of unit norm).")
      .def("path_for", &FeatureStore::PathFor, py::arg("image_name"))
      .def_property_readonly("extractions", &FeatureStore::extractions);

  py::class_<ScoredImage>(m, "ScoredImage")
      .def_readonly("image_id", &ScoredImage::image_id)
      .def_readonly("score", &ScoredImage::score)
      .def("__repr__", [](const ScoredImage& s) {
        return "ScoredImage(" + std::to_string(s.image_id) + ", " + std::to_string(s.score) + ")";
      });
  py::class_<Retriever>(m, "Retriever")
      .def("retrieve", &Retriever::Retrieve, py::arg("images"), py::arg("top_k"),
           py::arg("exclude_temporal_window") = 0, py::call_guard<py::gil_scoped_release>());
  py::class_<GpsRetrieverOptions> gps_options(m, "GpsRetrieverOptions");
  gps_options.def(py::init<>()).def_readwrite("max_distance", &GpsRetrieverOptions::max_distance);
  MakeDataclass(gps_options);
  py::class_<GpsRetriever, Retriever>(m, "GpsRetriever")
      .def(py::init<const GpsRetrieverOptions&>(), py::arg_v("options", GpsRetrieverOptions(), "GpsRetrieverOptions()"));
  py::class_<VladOptions> vlad_options(m, "VladOptions");
  vlad_options.def(py::init<>())
      .def_readwrite("vocabulary_size", &VladOptions::vocabulary_size)
      .def_readwrite("descriptors_per_image", &VladOptions::descriptors_per_image)
      .def_readwrite("kmeans_iterations", &VladOptions::kmeans_iterations)
      .def_readwrite("seed", &VladOptions::seed)
      .def_readwrite("standardize_per_flight", &VladOptions::standardize_per_flight);
  MakeDataclass(vlad_options);
  py::class_<VladRetriever, Retriever>(m, "VladRetriever")
      .def(py::init<const FeatureStore&, const VladOptions&>(), py::arg("store"),
           py::arg_v("options", VladOptions(), "VladOptions()"), py::keep_alive<1, 2>());

  py::class_<VerificationOptions> verification(m, "VerificationOptions");
  verification.def(py::init<>())
      .def_readwrite("max_epipolar_error", &VerificationOptions::max_epipolar_error)
      .def_readwrite("confidence", &VerificationOptions::confidence)
      .def_readwrite("max_iterations", &VerificationOptions::max_iterations)
      .def_readwrite("grid_size", &VerificationOptions::grid_size)
      .def_readwrite("min_weight", &VerificationOptions::min_weight, "tau; None: the matcher's calibrated value")
      .def_readwrite("min_matches", &VerificationOptions::min_matches)
      .def_readwrite("guided_matching", &VerificationOptions::guided_matching)
      .def_readwrite("guided_min_inliers", &VerificationOptions::guided_min_inliers)
      .def_readwrite("guided_min_inlier_ratio", &VerificationOptions::guided_min_inlier_ratio)
      .def_readwrite("guided_window", &VerificationOptions::guided_window)
      .def_readwrite("guided_neighbours", &VerificationOptions::guided_neighbours)
      .def_readwrite("guided_neighbour_radius", &VerificationOptions::guided_neighbour_radius)
      .def_readwrite("guided_distance_quantile", &VerificationOptions::guided_distance_quantile);
  MakeDataclass(verification);
  py::class_<RetrievalCandidateOptions> retrieval(m, "RetrievalCandidateOptions");
  retrieval.def(py::init<>())
      .def_readwrite("k", &RetrievalCandidateOptions::k)
      .def_readwrite("keep", &RetrievalCandidateOptions::keep)
      .def_readwrite("ratio", &RetrievalCandidateOptions::ratio);
  MakeDataclass(retrieval);
  py::class_<PredictedPropagationOptions> predicted(m, "PredictedPropagationOptions");
  predicted.def(py::init<>())
      .def_readwrite("enabled", &PredictedPropagationOptions::enabled)
      .def_readwrite("min_overlap", &PredictedPropagationOptions::min_overlap)
      .def_readwrite("max_per_image", &PredictedPropagationOptions::max_per_image)
      .def_readwrite("max_rounds", &PredictedPropagationOptions::max_rounds);
  MakeDataclass(predicted);
  py::class_<GraphBuilderOptions> builder(m, "GraphBuilderOptions");
  builder.def(py::init<>())
      .def_readwrite("temporal_window", &GraphBuilderOptions::temporal_window)
      .def_readwrite("retrieval", &GraphBuilderOptions::retrieval)
      .def_readwrite("propagation", &GraphBuilderOptions::propagation)
      .def_readwrite("predicted", &GraphBuilderOptions::predicted)
      .def_readwrite("reconnect", &GraphBuilderOptions::reconnect)
      .def_readwrite("min_weak_pair_inliers", &GraphBuilderOptions::min_weak_pair_inliers)
      .def_readwrite("verification", &GraphBuilderOptions::verification)
      .def_readwrite("num_threads", &GraphBuilderOptions::num_threads)
      .def_readwrite("feature_memory_mb", &GraphBuilderOptions::feature_memory_mb)
      .def_static("preset", &GraphBuilderOptions::Preset, py::arg("name"), "paper | wide");
  MakeDataclass(builder);
  py::class_<GraphStats>(m, "GraphStats")
      .def_readonly("proposed", &GraphStats::proposed)
      .def_readonly("verified", &GraphStats::verified)
      .def_readonly("pairs_tried", &GraphStats::pairs_tried)
      .def_readonly("feature_seconds", &GraphStats::feature_seconds)
      .def_readonly("verification_seconds", &GraphStats::verification_seconds)
      .def_readonly("components", &GraphStats::components);
  py::class_<PairAttempt>(m, "PairAttempt", "One verified candidate pair, kept or not.")
      .def_readonly("image_id1", &PairAttempt::image_id1)
      .def_readonly("image_id2", &PairAttempt::image_id2)
      .def_readonly("kind", &PairAttempt::kind)
      .def_readonly("num_matches", &PairAttempt::num_matches)
      .def_readonly("num_inliers", &PairAttempt::num_inliers)
      .def_readonly("weight", &PairAttempt::weight)
      .def_readonly("guided", &PairAttempt::guided);
  py::class_<GraphBuildResult>(m, "GraphBuildResult")
      .def_readonly("graph", &GraphBuildResult::graph)
      .def_readonly("attempts", &GraphBuildResult::attempts)
      .def_readonly("stats", &GraphBuildResult::stats)
      .def("inlier_matches",
           [](const GraphBuildResult& r, image_t a, image_t b) {
             const auto it = r.inlier_matches.find(PairKey(a, b));
             G3AR_CHECK_ARG(it != r.inlier_matches.end(), "no edge between images {} and {}", a, b);
             Eigen::Matrix<uint32_t, Eigen::Dynamic, 2, Eigen::RowMajor> pairs(it->second.size(), 2);
             for (size_t k = 0; k < it->second.size(); ++k) pairs.row(k) << it->second[k].first, it->second[k].second;
             return pairs;
           },
           py::arg("image_id1"), py::arg("image_id2"), "(M, 2) keypoint indices, smaller image id first")
      .def_property_readonly(
          "weak_pairs",
          [](const GraphBuildResult& r) {
            std::vector<std::pair<image_t, image_t>> pairs;
            for (const auto& [key, matches] : r.weak_matches) {
              pairs.emplace_back(static_cast<image_t>(key >> 32), static_cast<image_t>(key & 0xffffffffu));
            }
            std::sort(pairs.begin(), pairs.end());
            return pairs;
          },
          "The verified pairs below tau whose inlier matches were kept for tracks, (smaller id, larger id)")
      .def("track_matches",
           [](const GraphBuildResult& r) {
             auto all = r.inlier_matches;
             all.insert(r.weak_matches.begin(), r.weak_matches.end());
             return all;
           },
           "The edges' and the weak pairs' inlier matches, as refine_reconstruction takes them");
  m.def("save_graph_build_result", &SaveGraphBuildResult, py::arg("result"), py::arg("folder"),
        "Writes FOLDER/graph.g3g and FOLDER/matches.g3m.");
  m.def("load_graph_build_result", &LoadGraphBuildResult, py::arg("folder"));
}

}  // namespace g3ar::bindings
