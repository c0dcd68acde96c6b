#include "g3ar/estimators/absolute_pose.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "g3ar/core/error.h"

namespace g3ar {

std::optional<Rigid3d> EstimateAbsolutePose(const std::vector<Eigen::Vector3d>& points,
                                            const std::vector<Eigen::Vector2d>& rays,
                                            const AbsolutePoseOptions& options) {
  G3AR_CHECK_ARG(points.size() == rays.size(), "absolute pose: {} points for {} rays", points.size(), rays.size());
  if (points.size() < std::max<size_t>(options.min_inliers, 4)) return std::nullopt;
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  object.reserve(points.size());
  image.reserve(rays.size());
  for (size_t m = 0; m < points.size(); ++m) {
    object.emplace_back(points[m].x(), points[m].y(), points[m].z());
    image.emplace_back(rays[m].x(), rays[m].y());
  }
  const cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  try {
    if (!cv::solvePnPRansac(object, image, K, cv::noArray(), rvec, tvec, false, options.max_iterations,
                            static_cast<float>(options.max_error), options.confidence, inliers, cv::SOLVEPNP_AP3P) ||
        inliers.size() < options.min_inliers) {
      return std::nullopt;
    }
    std::vector<cv::Point3d> object_inliers;
    std::vector<cv::Point2d> image_inliers;
    for (int m : inliers) {
      object_inliers.push_back(object[m]);
      image_inliers.push_back(image[m]);
    }
    cv::solvePnP(object_inliers, image_inliers, K, cv::noArray(), rvec, tvec, false, cv::SOLVEPNP_SQPNP);
    if (options.refine) cv::solvePnPRefineLM(object_inliers, image_inliers, K, cv::noArray(), rvec, tvec);
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d rotation;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) rotation(r, c) = R.at<double>(r, c);
  }
  return Rigid3d(Eigen::Quaterniond(rotation), Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2)));
}

}  // namespace g3ar
