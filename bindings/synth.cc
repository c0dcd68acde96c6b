#include "g3ar/synth/synthetic_chunks.h"
#include "helpers.h"


namespace g3ar::bindings {

void BindSynth(py::module_& m) {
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
