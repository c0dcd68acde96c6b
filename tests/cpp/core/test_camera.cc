#include <catch2/catch.hpp>

#include "g3ar/core/camera.h"

using namespace g3ar;
using Catch::Matchers::Contains;

TEST_CASE("pinhole projection and back-projection round trip, with and without distortion") {
  Camera camera = Camera::FromFieldOfView(1600, 1200, 70.0);
  REQUIRE(camera.fx == Approx(800.0 / std::tan(35.0 * M_PI / 180.0)));
  REQUIRE(camera.cx == Approx(799.5));  // integer pixel centres: image centre at (W-1)/2
  for (double k1 : {0.0, -0.08}) {
    camera.k1 = k1;
    camera.k2 = k1 == 0.0 ? 0.0 : 0.01;
    const Eigen::Vector3d point(3.0, -2.0, 10.0);
    const Eigen::Vector2d pixel = camera.ImgFromCam(point);
    const Eigen::Vector2d normalized = camera.CamFromImg(pixel);
    REQUIRE((normalized - point.head<2>() / point.z()).norm() < 1e-12);
  }
}

TEST_CASE("camera conventions and rescaling") {
  const Camera camera = Camera::FromFieldOfView(1600, 1200, 60.0);
  const Camera colmap = camera.WithConvention(PixelConvention::kHalfCenters);
  REQUIRE(colmap.cx == Approx(800.0));
  REQUIRE(colmap.WithConvention(PixelConvention::kIntegerCenters).cx == Approx(camera.cx));
  // Downscaling by 4: the image centre stays the image centre in both conventions.
  const Camera small = camera.Rescaled(0.25, 0.25, 400, 300);
  REQUIRE(small.cx == Approx(199.5));
  REQUIRE(small.fx == Approx(camera.fx / 4));
  REQUIRE(PixelConventionFromName(PixelConventionName(PixelConvention::kHalfCenters)) ==
          PixelConvention::kHalfCenters);
  REQUIRE_THROWS_WITH(PixelConventionFromName("corner"), Contains("unknown pixel convention"));
}

TEST_CASE("camera validation names the bad field") {
  Camera camera = Camera::FromFieldOfView(100, 100, 60.0);
  camera.fy = -1;
  REQUIRE_THROWS_WITH(camera.Check(), Contains("focal lengths"));
  camera.fy = camera.fx;
  camera.cx = NAN;
  REQUIRE_THROWS_WITH(camera.Check(), Contains("principal point"));
  REQUIRE_THROWS_WITH(Camera::FromFieldOfView(0, 10, 60), Contains("image size"));
  REQUIRE_THROWS_WITH(Camera::FromFieldOfView(10, 10, 190), Contains("field of view"));
}
