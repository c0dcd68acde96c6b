target_sources(g3ar PRIVATE
  binary_io.cc
  camera.cc
  csv.cc
  geodesy.cc
  image_collection.cc
  image_metadata.cc
  logging.cc
  progress.cc
  reconstruction.cc
  rigid3.cc
  sim3.cc
  threading.cc)
