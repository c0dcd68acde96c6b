#include "g3ar/synth/simulated_backbone.h"
#include "g3ar/synth/survey.h"
#include "g3ar/synth/synthetic_chunks.h"
#include "helpers.h"


namespace g3ar::bindings {

namespace {

using Points = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

py::array_t<uint8_t> RgbArray(const RenderedView& view) {
  py::array_t<uint8_t> rgb({view.height, view.width, 3});
  std::copy(view.rgb.begin(), view.rgb.end(), rgb.mutable_data());
  return rgb;
}

void BindScene(py::module_& m) {
  py::enum_<SurfaceMaterial>(m, "SurfaceMaterial")
      .value("ground", SurfaceMaterial::kGround)
      .value("roof", SurfaceMaterial::kRoof)
      .value("facade", SurfaceMaterial::kFacade)
      .value("tree", SurfaceMaterial::kTree);
  py::class_<SceneOptions> options(m, "SceneOptions", "A synthetic city: terrain, roads, fields, buildings, trees.");
  options.def(py::init<>())
      .def_readwrite("size_x", &SceneOptions::size_x)
      .def_readwrite("size_y", &SceneOptions::size_y)
      .def_readwrite("margin", &SceneOptions::margin)
      .def_readwrite("terrain_resolution", &SceneOptions::terrain_resolution)
      .def_readwrite("terrain_amplitude", &SceneOptions::terrain_amplitude)
      .def_readwrite("block_size", &SceneOptions::block_size)
      .def_readwrite("road_width", &SceneOptions::road_width)
      .def_readwrite("building_density", &SceneOptions::building_density)
      .def_readwrite("min_building_height", &SceneOptions::min_building_height)
      .def_readwrite("max_building_height", &SceneOptions::max_building_height)
      .def_readwrite("gabled_roof_fraction", &SceneOptions::gabled_roof_fraction)
      .def_readwrite("trees_per_hectare", &SceneOptions::trees_per_hectare)
      .def_readwrite("seed", &SceneOptions::seed)
      .def("check", &SceneOptions::Check);
  MakeDataclass(options);

  py::class_<Scene>(m, "Scene")
      .def_static("generate", &Scene::Generate, py::arg("options"))
      .def_property_readonly("options", &Scene::options)
      .def_property_readonly("num_triangles", [](const Scene& s) { return s.triangles().size(); })
      .def_property_readonly("vertices",
                             [](const Scene& s) {
                               Points v(s.vertices().size(), 3);
                               for (size_t k = 0; k < s.vertices().size(); ++k) v.row(k) = s.vertices()[k].transpose();
                               return v;
                             })
      .def_property_readonly("triangles",
                             [](const Scene& s) {
                               Eigen::Matrix<uint32_t, Eigen::Dynamic, 3, Eigen::RowMajor> t(s.triangles().size(), 3);
                               for (size_t k = 0; k < s.triangles().size(); ++k) {
                                 t.row(k) << s.triangles()[k].v0, s.triangles()[k].v1, s.triangles()[k].v2;
                               }
                               return t;
                             })
      .def("terrain_height", &Scene::TerrainHeight, py::arg("x"), py::arg("y"))
      .def("color", &Scene::Color, py::arg("point"), py::arg("triangle"), py::arg("footprint"))
      .def("ray_cast",
           [](const Scene& s, const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) {
             size_t triangle = 0;
             const double distance = s.RayCast(origin, direction.normalized(), &triangle);
             return distance < 0 ? py::object(py::none()) : py::object(py::make_tuple(distance, triangle));
           },
           py::arg("origin"), py::arg("direction"), "(distance, triangle) of the first hit, or None")
      .def("sample_points",
           [](const Scene& s, double spacing) {
             std::vector<Eigen::Vector3d> points;
             std::vector<Eigen::Vector3f> colors;
             {
               py::gil_scoped_release release;
               s.SamplePoints(spacing, &points, &colors);
             }
             Points p(points.size(), 3);
             Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor> c(points.size(), 3);
             for (size_t k = 0; k < points.size(); ++k) {
               p.row(k) = points[k].transpose();
               c.row(k) = (colors[k] * 255.0f).array().round().cast<uint8_t>().transpose();
             }
             return py::make_tuple(p, c);
           },
           py::arg("spacing"), "(points (N, 3), colors (N, 3) uint8) on the surveyed area");

  py::class_<RenderOptions> render(m, "RenderOptions");
  render.def(py::init<>())
      .def_readwrite("supersampling", &RenderOptions::supersampling)
      .def_readwrite("render_color", &RenderOptions::render_color)
      .def_readwrite("near", &RenderOptions::near);
  MakeDataclass(render);
  py::class_<RenderedView>(m, "RenderedView")
      .def_readonly("width", &RenderedView::width)
      .def_readonly("height", &RenderedView::height)
      .def_property_readonly("rgb", &RgbArray, "(H, W, 3) uint8")
      .def_readonly("depth", &RenderedView::depth, "(H, W) float32, 0 where no surface")
      .def_readonly("triangle", &RenderedView::triangle);
  m.def("render_view", &RenderView, py::arg("scene"), py::arg("camera"), py::arg("cam_from_world"),
        py::arg_v("options", RenderOptions(), "RenderOptions()"), py::call_guard<py::gil_scoped_release>());
}

void BindSurvey(py::module_& m) {
  py::enum_<FlightPattern> pattern(m, "FlightPattern");
  pattern.value("lawnmower", FlightPattern::kLawnmower)
      .value("oblique", FlightPattern::kOblique)
      .value("orbit", FlightPattern::kOrbit);
  AcceptStringNames(pattern, &FlightPatternFromName, &FlightPatternName);
  py::enum_<FrameOrder> order(m, "FrameOrder");
  order.value("kept", FrameOrder::kKept).value("shuffled", FrameOrder::kShuffled).value("dropped", FrameOrder::kDropped);
  AcceptStringNames(order, &FrameOrderFromName, &FrameOrderName);

  py::class_<FlightSpec> flight(m, "FlightSpec", "One flight: pattern, area, altitude, overlaps, GPS noise.");
  flight.def(py::init<>())
      .def_readwrite("name", &FlightSpec::name)
      .def_readwrite("pattern", &FlightSpec::pattern)
      .def_readwrite("center", &FlightSpec::center)
      .def_readwrite("half_extent", &FlightSpec::half_extent)
      .def_readwrite("altitude", &FlightSpec::altitude)
      .def_readwrite("strip_heading_deg", &FlightSpec::strip_heading_deg)
      .def_readwrite("front_overlap", &FlightSpec::front_overlap)
      .def_readwrite("side_overlap", &FlightSpec::side_overlap)
      .def_readwrite("pitch_deg", &FlightSpec::pitch_deg)
      .def_readwrite("num_headings", &FlightSpec::num_headings)
      .def_readwrite("orbit_radius", &FlightSpec::orbit_radius)
      .def_readwrite("orbit_images", &FlightSpec::orbit_images)
      .def_readwrite("speed", &FlightSpec::speed)
      .def_readwrite("start_time", &FlightSpec::start_time)
      .def_readwrite("frame_order", &FlightSpec::frame_order)
      .def_readwrite("gps_noise_horizontal", &FlightSpec::gps_noise_horizontal)
      .def_readwrite("gps_noise_vertical", &FlightSpec::gps_noise_vertical)
      .def_readwrite("heading_noise_deg", &FlightSpec::heading_noise_deg)
      .def("check", &FlightSpec::Check);
  MakeDataclass(flight);
  py::class_<PlannedView>(m, "PlannedView")
      .def_readonly("cam_from_world", &PlannedView::cam_from_world)
      .def_readonly("timestamp", &PlannedView::timestamp);
  m.attr("GROUND_TRUTH_VERSION") = kGroundTruthVersion;
  m.def("plan_flight", &PlanFlight, py::arg("spec"), py::arg("camera"));
  m.def("look_along", &LookAlong, py::arg("center"), py::arg("forward"), py::arg("up_hint"));

  py::class_<SurveyOptions> options(m, "SurveyOptions", "Scene, camera and flights of a synthetic survey.");
  options.def(py::init<>())
      .def_readwrite("preset", &SurveyOptions::preset)
      .def_readwrite("scene", &SurveyOptions::scene)
      .def_readwrite("image_width", &SurveyOptions::image_width)
      .def_readwrite("image_height", &SurveyOptions::image_height)
      .def_readwrite("horizontal_fov_deg", &SurveyOptions::horizontal_fov_deg)
      .def_readwrite("flights", &SurveyOptions::flights)
      .def_readwrite("enu_origin", &SurveyOptions::enu_origin)
      .def_readwrite("render", &SurveyOptions::render)
      .def_readwrite("seed", &SurveyOptions::seed)
      .def_static("preset_options", &SurveyOptions::Preset, py::arg("name"), py::arg("seed") = 0,
                  "tiny | small | city | large | xlarge")
      .def_static("preset_names", &SurveyOptions::PresetNames)
      .def("check", &SurveyOptions::Check);
  MakeDataclass(options);

  py::class_<SurveyImage>(m, "SurveyImage")
      .def_readonly("name", &SurveyImage::name)
      .def_readonly("flight", &SurveyImage::flight)
      .def_readonly("plan_index", &SurveyImage::plan_index)
      .def_readonly("frame", &SurveyImage::frame)
      .def_readonly("timestamp", &SurveyImage::timestamp)
      .def_readonly("cam_from_world", &SurveyImage::cam_from_world)
      .def_readonly("gps", &SurveyImage::gps)
      .def_readonly("attitude_deg", &SurveyImage::attitude_deg,
                    "roll 0, pitch of the optical axis (-90: nadir), yaw: the heading the image top faces");
  py::class_<DatasetWriteOptions> write(m, "DatasetWriteOptions");
  write.def(py::init<>())
      .def_readwrite("depth_maps", &DatasetWriteOptions::depth_maps)
      .def_readwrite("jpeg_quality", &DatasetWriteOptions::jpeg_quality)
      .def_readwrite("point_spacing", &DatasetWriteOptions::point_spacing)
      .def_readwrite("num_threads", &DatasetWriteOptions::num_threads);
  MakeDataclass(write);

  py::class_<EnuFrame>(m, "EnuFrame", "Local east-north-up frame at a WGS84 origin (lat, lon, alt).")
      .def(py::init<const Eigen::Vector3d&>(), py::arg("origin_lat_lon_alt"))
      .def("enu_from_geodetic", &EnuFrame::EnuFromGeodetic, py::arg("lat_lon_alt"))
      .def("geodetic_from_enu", &EnuFrame::GeodeticFromEnu, py::arg("enu"))
      .def_property_readonly("origin", &EnuFrame::origin);

  py::class_<SyntheticSurvey, std::shared_ptr<SyntheticSurvey>>(
      m, "SyntheticSurvey", "A synthetic multi-flight survey with exact ground truth.")
      .def_static("make", [](const SurveyOptions& options) {
                    py::gil_scoped_release release;
                    return std::make_shared<SyntheticSurvey>(SyntheticSurvey::Make(options));
                  }, py::arg("options"))
      .def_property_readonly("options", &SyntheticSurvey::options)
      .def_property_readonly("scene", &SyntheticSurvey::scene, py::return_value_policy::reference_internal)
      .def_property_readonly("camera", &SyntheticSurvey::camera)
      .def_property_readonly("images", &SyntheticSurvey::images)
      .def_property_readonly("enu", &SyntheticSurvey::enu)
      .def_property_readonly("num_images", [](const SyntheticSurvey& s) { return s.images().size(); })
      .def("find_image", &SyntheticSurvey::FindImage, py::arg("name"))
      .def("render", py::overload_cast<size_t, const RenderOptions&>(&SyntheticSurvey::Render, py::const_),
           py::arg("index"), py::arg_v("options", RenderOptions(), "RenderOptions()"),
           py::call_guard<py::gil_scoped_release>())
      .def("collection", &SyntheticSurvey::Collection, py::arg("images_root") = std::filesystem::path())
      .def("ground_truth", &SyntheticSurvey::GroundTruth, py::arg("collection"))
      .def("write_dataset", &SyntheticSurvey::WriteDataset, py::arg("root"),
           py::arg_v("options", DatasetWriteOptions(), "DatasetWriteOptions()"),
           py::call_guard<py::gil_scoped_release>())
      .def("__len__", [](const SyntheticSurvey& s) { return s.images().size(); })
      .def("__repr__", [](const SyntheticSurvey& s) {
        return "SyntheticSurvey(preset='" + s.options().preset + "', images=" + std::to_string(s.images().size()) +
               ", flights=" + std::to_string(s.options().flights.size()) +
               ", triangles=" + std::to_string(s.scene().triangles().size()) + ")";
      });

  py::class_<SimulatedBackboneOptions> backbone_options(
      m, "SimulatedBackboneOptions", "Error model of the simulated (not neural) backbone.");
  backbone_options.def(py::init<>())
      .def_readwrite("name", &SimulatedBackboneOptions::name)
      .def_readwrite("model_width", &SimulatedBackboneOptions::model_width)
      .def_readwrite("model_height", &SimulatedBackboneOptions::model_height)
      .def_readwrite("rotation_noise_deg", &SimulatedBackboneOptions::rotation_noise_deg)
      .def_readwrite("translation_noise", &SimulatedBackboneOptions::translation_noise)
      .def_readwrite("depth_noise", &SimulatedBackboneOptions::depth_noise)
      .def_readwrite("depth_outlier_fraction", &SimulatedBackboneOptions::depth_outlier_fraction)
      .def_readwrite("edge_bleeding_px", &SimulatedBackboneOptions::edge_bleeding_px)
      .def_readwrite("focal_error", &SimulatedBackboneOptions::focal_error)
      .def_readwrite("max_chunk_scale", &SimulatedBackboneOptions::max_chunk_scale)
      .def_readwrite("colors", &SimulatedBackboneOptions::colors)
      .def_readwrite("seed", &SimulatedBackboneOptions::seed)
      .def_static("preset", &SimulatedBackboneOptions::Preset, py::arg("name"), "exact | vggt | pi3 | da3")
      .def("check", &SimulatedBackboneOptions::Check);
  MakeDataclass(backbone_options);

  py::class_<SimulatedBackbone, Backbone>(m, "SimulatedBackbone",
                                "Simulates a feed-forward backbone's chunk predictions from a survey's ground truth.")
      .def(py::init([](std::shared_ptr<SyntheticSurvey> survey, const SimulatedBackboneOptions& options) {
             return std::make_unique<SimulatedBackbone>(std::move(survey), options);
           }),
           py::arg("survey"), py::arg_v("options", SimulatedBackboneOptions(), "SimulatedBackboneOptions()"),
           py::keep_alive<1, 2>())
      .def_property_readonly("name", &SimulatedBackbone::Name)
      .def_property_readonly("options", &SimulatedBackbone::options)
      .def("predict", &SimulatedBackbone::Predict, py::arg("images"), py::arg("chunk"),
           py::call_guard<py::gil_scoped_release>())
      .def("chunk_frames", &SimulatedBackbone::ChunkFrames, "true chunk_from_world of each predicted chunk");
}

}  // namespace

void BindSynth(py::module_& m) {
  BindScene(m);
  BindSurvey(m);
  py::class_<SyntheticChunksOptions> options(m, "SyntheticChunksOptions",
                                             "A synthetic nadir survey cut into chunks with random Sim(3) frames.");
  options.def(py::init<>())
      .def_readwrite("num_flights", &SyntheticChunksOptions::num_flights)
      .def_readwrite("strips_per_flight", &SyntheticChunksOptions::strips_per_flight)
      .def_readwrite("images_per_strip", &SyntheticChunksOptions::images_per_strip)
      .def_readwrite("image_spacing", &SyntheticChunksOptions::image_spacing)
      .def_readwrite("strip_spacing", &SyntheticChunksOptions::strip_spacing)
      .def_readwrite("altitude", &SyntheticChunksOptions::altitude)
      .def_readwrite("terrain_amplitude", &SyntheticChunksOptions::terrain_amplitude)
      .def_readwrite("horizontal_fov_deg", &SyntheticChunksOptions::horizontal_fov_deg)
      .def_readwrite("image_width", &SyntheticChunksOptions::image_width)
      .def_readwrite("image_height", &SyntheticChunksOptions::image_height)
      .def_readwrite("chunk_core_size", &SyntheticChunksOptions::chunk_core_size)
      .def_readwrite("chunk_max_size", &SyntheticChunksOptions::chunk_max_size)
      .def_readwrite("proximity_radius", &SyntheticChunksOptions::proximity_radius)
      .def_readwrite("dense", &SyntheticChunksOptions::dense)
      .def_readwrite("model_width", &SyntheticChunksOptions::model_width)
      .def_readwrite("model_height", &SyntheticChunksOptions::model_height)
      .def_readwrite("num_landmarks", &SyntheticChunksOptions::num_landmarks)
      .def_readwrite("rotation_noise_deg", &SyntheticChunksOptions::rotation_noise_deg)
      .def_readwrite("translation_noise", &SyntheticChunksOptions::translation_noise)
      .def_readwrite("depth_noise", &SyntheticChunksOptions::depth_noise)
      .def_readwrite("depth_outlier_fraction", &SyntheticChunksOptions::depth_outlier_fraction)
      .def_readwrite("max_chunk_scale", &SyntheticChunksOptions::max_chunk_scale)
      .def_readwrite("seed", &SyntheticChunksOptions::seed)
      .def("check", &SyntheticChunksOptions::Check);
  MakeDataclass(options);

  py::class_<SyntheticChunks>(m, "SyntheticChunks")
      .def_readonly("ground_truth", &SyntheticChunks::ground_truth)
      .def_readonly("graph", &SyntheticChunks::graph)
      .def_readonly("chunks", &SyntheticChunks::chunks)
      .def_readonly("predictions", &SyntheticChunks::predictions)
      .def_readonly("chunk_from_world", &SyntheticChunks::chunk_from_world)
      .def_readonly("landmarks", &SyntheticChunks::landmarks);
  m.def("make_synthetic_chunks", &MakeSyntheticChunks, py::arg_v("options", SyntheticChunksOptions(), "SyntheticChunksOptions()"),
        py::call_guard<py::gil_scoped_release>());
  m.def("synthetic_terrain_height", &SyntheticTerrainHeight, py::arg("x"), py::arg("y"), py::arg("amplitude"));
}

}  // namespace g3ar::bindings
