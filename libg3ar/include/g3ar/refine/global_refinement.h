// The global refinement after the merge (docs/architecture.md, "refine/"): tracks over the whole
// reconstruction from the inlier matches the graph stage verified (joined by union-find, the
// strongest pairs first, a match that would put an image twice into a track left out),
// triangulated with the merged poses, then rounds of a robust bundle adjustment over every registered image and track with intrinsics
// shared per physical camera, each followed by outlier filtering and re-triangulation of every
// track from the adjusted cameras, as COLMAP's final global adjustment does. The tracks come
// from the graph, not from the backbone, so this works for every backbone.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/core/sim3.h"
#include "g3ar/estimators/triangulation.h"
#include "g3ar/features/matcher.h"
#include "g3ar/features/tracks.h"

namespace g3ar {

enum class RefineMode : uint8_t {
  kNone = 0,              // the merged model as it is
  kBundleAdjustment = 1,  // tracks, triangulation, global bundle adjustment
};
const char* RefineModeName(RefineMode mode);  // none | ba
RefineMode RefineModeFromName(const std::string& name);

// An observation beyond this many times the median error counts to RefineRound::outlier_share.
inline constexpr double kOutlierMedianRatio = 10.0;

struct RefineOptions {
  RefineMode mode = RefineMode::kBundleAdjustment;
  // Rounds of adjust -> filter -> re-triangulate; each round's adjustment starts from the last.
  int rounds = 2;  // odm_seneca: a third round changed the ATE by 0.4 mm and took 12% more time
  int max_iterations = 30;            // Ceres iterations of each round's adjustment (a cap)
  // The cap of the first round when pose-guided matching follows it (0: max_iterations). That
  // round only has to bring the merged poses within the guided matching's epipolar tolerance;
  // the rounds after it start from there and converge. 10 kept odm_seneca's and tiny's ATE and
  // cut odm_seneca's refinement by 40%, but on `large` (merged poses metres off) round 2 then
  // failed and the refinement was rejected, hence 0 until that is understood.
  int first_round_iterations = 0;
  // A round stops when an iteration changes the cost by less than this fraction. 1e-4 stopped
  // odm_seneca, small and tiny after 12-19 iterations instead of the cap, with the same ATE in
  // half the time, but left the focal length / flying height mode of a nadir block without GPS
  // unconverged: 0.5-2.0% focal error on tests/python/test_refine.py's block (three seeds),
  // ATE up to 0.086 m, where 1e-6 gives 0.1-0.5% and 0.011-0.022 m.
  double function_tolerance = 1e-6;
  // Conjugate-gradient steps per linear solve where the iterative solver runs (more than
  // 1,000 variable poses; BundleAdjustmentOptions::max_linear_solver_iterations).
  int max_linear_solver_iterations = 200;
  // Invalid steps in a row that end a round (BundleAdjustmentOptions::max_consecutive_invalid_steps).
  int max_consecutive_invalid_steps = 5;
  // The iterative solver's reduced camera system formed explicitly
  // (BundleAdjustmentOptions::explicit_schur_complement).
  bool explicit_schur_complement = true;
  // Track selection (Theia's for bundle adjustment): a selecting round adjusts, in every cell of
  // this many pixels of each registered image, the best triangulated track the image observes
  // there (the most agreeing views, counted up to 10, then the smallest mean error), and more of
  // its best ones cell by cell until it observes track_selection_min_per_image of them; the other
  // tracks' points are then refined alone with the adjusted cameras (RefineRound::
  // points_refined_alone), filtered and re-triangulated with the rest. 0: every track adjusted.
  int track_selection_cell_px = 100;
  int track_selection_min_per_image = 100;
  // Selection only where the triangulated tracks hold more observations than this: a smaller
  // adjustment takes a few seconds, and on the tests' 24-image nadir blocks without GPS (30,000
  // observations, k1 refined from 0) the fewer tracks let the focal length / k1 / height mode
  // wander (ATE 0.11 m with every track, 0.16 - 0.61 m selected). odm_seneca has 341,000, tiny
  // 127,000.
  int track_selection_min_observations = 100000;
  // The first rounds that select (-1: all). The later rounds adjust every track, starting where
  // the selecting ones left the cameras, with at most polish_iterations iterations (0:
  // max_iterations). Selecting in round 1 only, then polishing 5 iterations, kept the ATE of
  // odm_seneca (0.137 -> 0.129 m) and `large` (0.507 -> 0.494 m) and cut their refinements from
  // 27.1 to 10.7 s and from 503 to 291 s; selecting in every round lost accuracy where the
  // points' noise limits it (tiny 0.0132 -> 0.0239 m; round 1 only: 0.0125 m). docs/merge.md.
  int track_selection_rounds = 1;
  int polish_iterations = 5;
  // A polishing round selects tracks too (and refines the other points alone) where the
  // triangulated tracks hold more observations than this; 0: it adjusts every track. For short
  // memory: on `large` 2,000,000 took the merge's peak from 4.34 to 2.42 GiB but the ATE from
  // 0.495 to 0.529 m, hence off by default.
  int polish_selection_min_observations = 0;
  // A polishing round refines the intrinsics too; false holds them where the selecting rounds
  // left them. The camera block that every observation of a physical camera shares puts a cell
  // into the reduced camera system that every point updates (under a lock); on `large` holding
  // it took round 2 from 84 to 69 s at the same ATE (0.444 / 0.442 m), but odm_seneca's two
  // cameras need their polish (0.079 -> 0.089 m). The fast preset holds them. docs/merge.md.
  bool polish_intrinsics = true;
  double loss_scale_px = 1.0;         // Cauchy loss scale (pixels); 0: squared loss in every round
  // The first robust_rounds rounds use the Cauchy loss (-1: all, unless the residuals' tail
  // says otherwise, below); the later ones (and the leftovers' round) plain least squares over
  // the observations the robust rounds kept, as COLMAP's mapper follows its robust local
  // adjustments with a squared-loss global one. See docs/merge.md.
  int robust_rounds = -1;
  // The loss follows the residuals: after a robust round, when at most this share of the
  // observations it kept lie beyond kOutlierMedianRatio (10) times their median error (a
  // near-Gaussian spread: the Rayleigh distribution of 2-D Gaussian errors puts about 1e-30
  // there), the later rounds use the squared loss, as COLMAP's global adjustment does
  // (RefineRound::outlier_share); a heavier tail keeps them robust. After round 1 real nadir photos had 0.29%
  // (odm_seneca) and 0.25% (brighton_beach), and came out nearer the COLMAP reference with the
  // squared loss (0.129 -> 0.080 m, 0.109 -> 0.094 m); the renderer's images had 1.8% (tiny:
  // keypoints on oblique views and repeated texture) and stay nearer their exact truth with the
  // Cauchy loss (tiny 0.0127 m, 0.0186 m squared). 0: off (robust_rounds alone decides).
  double squared_loss_max_outlier_share = 0.008;
  // Observations farther than this from their point's projection are dropped after each round
  // (COLMAP's filter_max_reproj_error: 4); triangulation uses its own limit below.
  double max_reprojection_px = 4.0;
  TriangulationOptions triangulation;  // robust triangulation of every track (error, angle)
  // Intrinsics: one camera per physical camera (image size and EXIF focal length) or one per image.
  bool share_intrinsics = true;
  bool refine_focal = true;
  bool refine_principal_point = false;
  bool refine_distortion = true;  // k1 (COLMAP's SIMPLE_RADIAL)
  bool refine_k2 = false;         // and k2 (RADIAL), with refine_distortion
  // Pose-guided matching after the first round (COLMAP's spatial matching, with the poses known):
  // each registered image is matched with the images of its component that see the most of its
  // points (guided_neighbors at most, each seeing at least guided_min_overlap of up to 256 of
  // them; only images whose viewing range reaches them are compared; an image that observes no
  // point, such as one a rescue chunk placed without a verified graph pair, takes the images
  // with the most of their points inside its view instead) and whose
  // pair the graph did not verify, among the keypoint pairs within guided_max_epipolar_px of the
  // adjusted poses' epipolar geometry (distortion removed). Pairs with guided_min_matches or more
  // matches join the tracks, which are then rebuilt and triangulated again. Needs the features
  // (RefineReconstruction's `features`) and two or more rounds.
  bool guided_matching = true;
  int guided_neighbors = 15;  // COLMAP's spatial matcher: 15 nearest
  double guided_min_overlap = 0.1;
  double guided_max_epipolar_px = 2.0;
  int guided_min_matches = 15;  // COLMAP's two-view minimum
  // Guided matches between keypoints neither of which observes a triangulated point start new
  // tracks, vouched for by their descriptors and the epipolar line alone. Off (the default), only
  // matches that extend or join triangulated tracks are kept: odm_seneca 0.0804 -> 0.0790 m
  // (rotation error max 0.40 -> 0.20 deg), brighton_beach 0.094 -> 0.084 m, tiny 0.0127 ->
  // 0.0099 m, `large` unchanged (0.495 m). docs/merge.md.
  bool guided_new_tracks = false;
  // How near its point's projection a guided match's keypoint must lie in the other image
  // (odm_seneca: 1 px loses the matches that help, 0.079 -> 0.091 m).
  double guided_max_reprojection_px = 4.0;
  // After the rounds, images no chunk registered are placed by PnP on the refined model's
  // triangulated tracks that their verified matches reach (at least min_registration_inliers
  // agreeing correspondences, a quarter of them), then adjusted with it once more. Where those
  // reach too few points and the features are given, the image is also matched (ratio and mutual
  // tests, no geometry: PnP verifies) with the leftover_partners registered images nearest to it
  // by GPS, else by capture order in its flight, as COLMAP's mapper finds 2-D / 3-D matches for
  // an image two-view geometry left out.
  // With a GPS position in the frame of a georeferenced component (PositionPriors), a pose with
  // fewer agreeing correspondences, at least min_gps_registration_inliers (and a quarter), or
  // with min_registration_inliers but under a quarter of them, is accepted when its centre lies within 3 times that component's median centre-to-GPS distance
  // (at least 1 m) of the image's GPS position: a low-texture frame (water, sand) reaches few
  // tracks, and a wrong PnP pose lands far from where the aircraft was. 0: off.
  bool register_leftovers = true;
  int min_registration_inliers = 30;
  int min_gps_registration_inliers = 12;
  int leftover_partners = 10;
  // The round after the leftovers are placed (or images placed again) adjusts them with the
  // leftover_neighbors registered images that share the most triangulated points with each, and
  // the points they observe, every other pose and the intrinsics held, as COLMAP's local bundle
  // adjustment does for a newly registered image; -1: the whole model, as the rounds do (on
  // `large` that round took 142 s to adjust 5 placed images among 5,560).
  int leftover_neighbors = 10;
  // Weak, robust priors on camera centres where the caller gives positions in the model's frame
  // (the merge: GPS in the local ENU frame of each georeferenced component). They fix that
  // component's gauge instead of held poses and keep long strips and nadir blocks from bending
  // (drift, doming); consumer GPS is metres off, so sigma is metres, under a Huber loss of
  // 2 sigma. Off: the gauge is held by poses and GPS only georeferences.
  bool position_prior = true;
  double prior_sigma_horizontal_m = 5.0;
  double prior_sigma_vertical_m = 10.0;
  // A registered image with fewer observations than this in a round keeps its pose through that
  // round (the points it sees still move): one or two points cannot hold a pose, which would
  // then follow its position prior, metres off (odm_seneca's IMG_0557, placed by a rescue chunk
  // with no verified graph pair, had one observation and ended 2.2 m off). After the rounds such
  // an image is placed again as the leftovers are (register_leftovers). 0: off.
  int min_image_observations = 10;
  // A registered image fewer than this fraction of whose observations of triangulated points
  // agree with its pose after the rounds (a merged pose metres off, which the adjustment could
  // not bring back) is placed again as the leftovers are, and the PnP pose replaces its own when
  // more correspondences agree with it (refinement.replaced_images). 0: off.
  double min_image_inlier_ratio = 0.25;
  // (A round whose solver fails or whose robust cost goes up rejects the refinement: the merged
  // model is kept and the reason reported.)
  int num_threads = -1;  // Ceres threads and triangulation threads (<= 0: all cores)
  void Check() const;
};

struct RefineRound {
  bool robust = true;  // the Cauchy loss (else squared)
  int iterations = 0;
  size_t priors = 0;                                   // position priors in the adjustment
  double initial_prior_rmse_m = 0, final_prior_rmse_m = 0;  // centre-to-prior distance, RMS
  size_t points = 0, observations = 0;                 // in the adjustment
  size_t points_refined_alone = 0;  // triangulated but not selected: refined with the cameras held
  double initial_rmse_px = 0, final_rmse_px = 0;       // before and after it (plain, no loss)
  // After a robust round (squared_loss_max_outlier_share > 0): the share of the observations the
  // filter kept whose error exceeds kOutlierMedianRatio times their median; -1: not measured.
  double outlier_share = -1;
  size_t filtered_observations = 0, filtered_points = 0;  // dropped afterwards
  size_t held_images = 0;  // poses kept for fewer than min_image_observations observations
  size_t local_images = 0;  // > 0: a local round, only these poses adjusted (leftover_neighbors)
  std::string solver_message;  // Ceres' termination message
  int invalid_steps = 0;       // Ceres steps whose linear solve failed or did not lower the model
  // Ceres failed after accepted steps: the round kept its last accepted step
  // (BundleAdjustmentSummary::stopped_early).
  bool stopped_early = false;
  // The adjustment failed (no usable step, the cost went up or a pose is not finite): this round
  // changed no pose; a failed first round leaves the merged model, a later one the previous round's.
  bool failed = false;
  double seconds = 0;
};

// What pose-guided matching found (RefineOptions::guided_matching).
struct GuidedMatchingSummary {
  size_t candidate_pairs = 0;  // pairs tried: overlapping by the model, not verified by the graph
  size_t matched_pairs = 0;    // with guided_min_matches or more matches, added to the tracks
  size_t matches = 0;          // in those pairs
  size_t failed_images = 0;    // whose features could not be read (their pairs left out)
  size_t failed_pairs = 0;     // the matcher threw on (left out, the first logged)
  double seconds = 0;
};

struct RefineSummary {
  bool applied = false;  // the refined cameras, poses and points replaced the merged ones
  std::string message;   // why not, or what was unusual
  TrackStats tracks;     // of the union-find over the graph's inlier matches
  size_t cameras = 0;    // intrinsics groups adjusted
  std::vector<uint32_t> prior_components;  // components whose gauge the position priors fixed
  // Each prior component's move onto its GPS positions (robust similarity from its camera centres
  // to them), applied to all its images and points: held poses move with the rest. Made before
  // the first round and again after each round's adjustment (whose damped steps leave the gauge
  // short of the priors' optimum), composed here.
  std::vector<std::pair<uint32_t, Sim3d>> prior_alignments;
  size_t tracks_in_model = 0;  // tracks with two or more registered images of one component
  size_t nonfinite_observations = 0;  // keypoints with NaN / infinite pixels, dropped
  size_t triangulated = 0;  // tracks that gave a point at the first triangulation
  size_t points = 0, observations = 0;  // in the final model
  double initial_rmse_px = 0, final_rmse_px = 0;  // first and last adjustment
  double mean_error_px = 0;  // mean reprojection error of the final observations
  // The backbone's dense points carried with the camera they came from (applied only).
  size_t dense_points_moved = 0;
  std::vector<RefineRound> rounds;
  GuidedMatchingSummary guided;
  std::vector<image_t> registered_images;  // placed by the refinement (register_leftovers)
  size_t leftover_spatial_pairs = 0;  // leftover / registered pairs matched for them (no verified pair)
  std::vector<image_t> gps_checked_images;  // of registered_images, those min_gps_registration_inliers let in
  // (and of replaced_images)
  // Registered images that fewer than min_image_observations points held after the rounds, placed
  // again as leftovers are (register_leftovers): those whose new pose PnP accepted, and those it
  // did not, with the reason, which follow the images of their chunk nearest them (their merged
  // pose moved by the similarity that took those from their merged poses to their refined ones).
  std::vector<image_t> replaced_images;
  std::vector<std::pair<image_t, std::string>> weak_images;
  std::vector<std::pair<image_t, std::string>> unplaced;  // images still not placed, and why
  double seconds = 0;
};

// The verified matches of the graph stage, keyed by (min id << 32 | max id), keypoint indices of
// the smaller id first (graph/graph_builder.h, GraphBuildResult::inlier_matches).
using PairInlierMatches = std::unordered_map<uint64_t, std::vector<std::pair<uint32_t, uint32_t>>>;
// The keypoints of an image (first pixel centre at (0, 0)), one per row, as the matches index them.
using KeypointSource = std::function<Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>(image_t)>;

// Features for pose-guided matching: an image's keypoints (as KeypointSource's) and descriptors,
// and the matcher that extracted them. Empty: the tracks come from the given matches only.
struct FeatureAccess {
  std::function<ImageFeatures(image_t)> features;
  const Matcher* matcher = nullptr;
  explicit operator bool() const { return features && matcher != nullptr; }
};

// Camera-centre priors for the refinement: positions in the frame of the listed components.
struct PositionPriors {
  std::unordered_map<image_t, Eigen::Vector3d> positions;
  std::vector<uint32_t> components;  // components in the positions' frame (georeferenced)
};

// Refines `reconstruction` in place and fills its sparse_points; images placed here join it, and
// its dense points follow the cameras they came from (point_image).
// Images keep their components, each adjusted in its own gauge: that of its position priors
// (three or more, not on one line), else one image's pose and one coordinate of another's held.
// A keypoint index beyond an image's keypoints throws std::invalid_argument; a keypoint source
// that throws for an image leaves that image's observations out (reported in message), as does a
// feature source that throws (its pose-guided pairs are left out).
RefineSummary RefineReconstruction(Reconstruction* reconstruction, const ImageCollection& images,
                                   const PairInlierMatches& matches, const KeypointSource& keypoints,
                                   const RefineOptions& options = {}, const PositionPriors& priors = {},
                                   const FeatureAccess& features = {});

}  // namespace g3ar
