#include <numeric>

#include <catch2/catch.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;

namespace {

const SyntheticSurvey& Tiny() {
  static const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  return survey;
}

std::vector<size_t> FlightImages(const SyntheticSurvey& survey, uint32_t flight) {
  std::vector<size_t> out;
  for (size_t k = 0; k < survey.images().size(); ++k) {
    if (survey.images()[k].flight == flight) out.push_back(k);
  }
  return out;
}

cv::Mat Gray(const RenderedView& view) {
  cv::Mat rgb(view.height, view.width, CV_8UC3, const_cast<uint8_t*>(view.rgb.data()));
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  return gray;
}

struct Verification {
  int inliers = 0;
  double weight = 0;  // w_ij = inliers x max(rho_a, rho_b), rho on a 10 x 10 grid (docs/graph.md)
};

double GridCoverage(const std::vector<cv::Point2f>& points, const std::vector<uchar>& mask, int width,
                    int height) {
  std::vector<uint8_t> cells(100, 0);
  for (size_t k = 0; k < points.size(); ++k) {
    if (!mask[k]) continue;
    const int cx = std::clamp(static_cast<int>(points[k].x * 10 / width), 0, 9);
    const int cy = std::clamp(static_cast<int>(points[k].y * 10 / height), 0, 9);
    cells[cy * 10 + cx] = 1;
  }
  return std::accumulate(cells.begin(), cells.end(), 0) / 100.0;
}

// SIFT, ratio-tested matches, fundamental matrix with USAC_MAGSAC: inliers and weight.
Verification Verify(const RenderedView& a, const RenderedView& b) {
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(4000);
  std::vector<cv::KeyPoint> ka, kb;
  cv::Mat da, db;
  sift->detectAndCompute(Gray(a), cv::noArray(), ka, da);
  sift->detectAndCompute(Gray(b), cv::noArray(), kb, db);
  if (ka.size() < 8 || kb.size() < 8) return {};
  cv::BFMatcher matcher(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(da, db, knn, 2);
  std::vector<cv::Point2f> pa, pb;
  for (const auto& m : knn) {
    if (m.size() == 2 && m[0].distance < 0.8f * m[1].distance) {
      pa.push_back(ka[m[0].queryIdx].pt);
      pb.push_back(kb[m[0].trainIdx].pt);
    }
  }
  if (pa.size() < 8) return {};
  std::vector<uchar> mask;
  const cv::Mat F = cv::findFundamentalMat(pa, pb, cv::USAC_MAGSAC, 1.0, 0.999, mask);
  if (F.empty()) return {};
  Verification result;
  result.inliers = cv::countNonZero(mask);
  result.weight = result.inliers * std::max(GridCoverage(pa, mask, a.width, a.height),
                                            GridCoverage(pb, mask, b.width, b.height));
  return result;
}

}  // namespace

TEST_CASE("rendered depth equals the ray-mesh intersection at sampled pixels") {
  const SyntheticSurvey& survey = Tiny();
  for (size_t index : {FlightImages(survey, 0)[5], FlightImages(survey, 1)[3]}) {
    const RenderedView view = survey.Render(index);
    const Rigid3d world_from_cam = survey.images()[index].cam_from_world.Inverse();
    const Camera& camera = survey.camera();
    int checked = 0;
    for (int k = 0; k < 60; ++k) {
      const int u = (k * 97) % view.width, v = (k * 61) % view.height;
      const Eigen::Vector3d ray_cam = Eigen::Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0);
      const Eigen::Vector3d direction = (world_from_cam.rotation * ray_cam).normalized();
      const double distance = survey.scene().RayCast(world_from_cam.translation, direction);
      if (distance < 0) {
        REQUIRE(view.depth(v, u) == 0.0f);
        continue;
      }
      const double expected = distance / ray_cam.norm();
      CAPTURE(index, u, v);
      REQUIRE(view.depth(v, u) == Approx(expected).epsilon(1e-5));
      ++checked;
    }
    REQUIRE(checked > 40);
  }
}

TEST_CASE("a surface point seen in two views has matching colours") {
  const SyntheticSurvey& survey = Tiny();
  const std::vector<size_t> nadir = FlightImages(survey, 0);
  const size_t ia = nadir[10], ib = nadir[11];
  const RenderedView a = survey.Render(ia), b = survey.Render(ib);
  const Camera& camera = survey.camera();
  const Rigid3d world_from_a = survey.images()[ia].cam_from_world.Inverse();
  const Rigid3d& b_from_world = survey.images()[ib].cam_from_world;
  double total_difference = 0;
  int compared = 0;
  for (int v = 20; v < a.height - 20; v += 23) {
    for (int u = 20; u < a.width - 20; u += 29) {
      const float z = a.depth(v, u);
      if (z <= 0) continue;
      const Eigen::Vector3d world = world_from_a * Eigen::Vector3d(z * (u - camera.cx) / camera.fx,
                                                                   z * (v - camera.cy) / camera.fy, z);
      const Eigen::Vector3d in_b = b_from_world * world;
      const Eigen::Vector2d pixel = camera.ImgFromCam(in_b);
      const int ub = static_cast<int>(std::lround(pixel.x())), vb = static_cast<int>(std::lround(pixel.y()));
      if (ub < 1 || vb < 1 || ub >= b.width - 1 || vb >= b.height - 1) continue;
      if (std::abs(b.depth(vb, ub) - in_b.z()) > 0.01 * in_b.z()) continue;  // occluded in b
      if (a.triangle(v, u) != b.triangle(vb, ub)) continue;  // at an edge
      for (int c = 0; c < 3; ++c) {
        total_difference += std::abs(int(a.rgb[(v * a.width + u) * 3 + c]) - int(b.rgb[(vb * b.width + ub) * 3 + c]));
      }
      ++compared;
    }
  }
  REQUIRE(compared > 100);
  REQUIRE(total_difference / (3.0 * compared) < 12.0);  // mean absolute difference, of 255
}

TEST_CASE("SIFT + fundamental-matrix verification: hundreds of inliers where views overlap, none elsewhere") {
  const SyntheticSurvey& survey = Tiny();
  const std::vector<size_t> nadir = FlightImages(survey, 0), oblique = FlightImages(survey, 1);
  const Verification nadir_pair = Verify(survey.Render(nadir[10]), survey.Render(nadir[11]));
  const Verification oblique_pair = Verify(survey.Render(oblique[5]), survey.Render(oblique[6]));
  // The two most distant nadir views share no ground.
  size_t far_a = nadir.front(), far_b = nadir.front();
  double best = 0;
  for (size_t i : nadir) {
    for (size_t j : nadir) {
      const double d = (survey.images()[i].cam_from_world.Inverse().translation -
                        survey.images()[j].cam_from_world.Inverse().translation).norm();
      if (d > best) {
        best = d;
        far_a = i;
        far_b = j;
      }
    }
  }
  const Verification disjoint = Verify(survey.Render(far_a), survey.Render(far_b));
  CAPTURE(nadir_pair.inliers, oblique_pair.inliers, disjoint.inliers, disjoint.weight, best);
  REQUIRE(nadir_pair.inliers >= 200);
  REQUIRE(oblique_pair.inliers >= 200);
  REQUIRE(nadir_pair.weight >= 200);  // a verified edge: w_ij >= tau
  // Views that share no ground: only the handful of chance consensus a minimal F fit always
  // finds, and no verified edge.
  REQUIRE(disjoint.inliers < 20);
  REQUIRE(disjoint.weight < 20);
}
