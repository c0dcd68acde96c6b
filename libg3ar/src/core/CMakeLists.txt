# Shared types and conventions: transforms, cameras, the image collection, reconstruction, I/O.
g3ar_add_library(core
  SOURCES atomic_file.cc binary_io.cc camera.cc csv.cc exif_reader.cc geodesy.cc image_collection.cc
          image_metadata.cc logging.cc progress.cc reconstruction.cc rigid3.cc sim3.cc threading.cc)
