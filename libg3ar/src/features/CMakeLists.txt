# Local features and matching: the Matcher interface, SIFT, descriptor nearest neighbours, tracks.
g3ar_add_library(features
  SOURCES feature_store.cc matcher_registry.cc nearest_neighbours.cc sift_matcher.cc tracks.cc
  DEPS core
  PRIVATE_LIBRARIES opencv_core opencv_imgcodecs opencv_imgproc opencv_features2d)
# Kernels for wider SIMD, each in its own file built with its own flags and chosen at run time
# on CPUs that have them (binaries stay portable): the float descriptor product for AVX2 + FMA,
# the quantized nearest-neighbour search for AVX-512 VNNI, for AVX-512BW without VNNI and for AVX2
# (GCC 12 warns falsely about the AVX-512 ones' _mm512_undefined_epi32 inside max / min intrinsics).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_sources(g3ar_features PRIVATE descriptor_products_avx2.cc nearest_neighbours_avx512.cc
                 nearest_neighbours_avx512bw.cc nearest_neighbours_avx2.cc)
  set_source_files_properties(descriptor_products_avx2.cc TARGET_DIRECTORY g3ar_features
                              PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  set_source_files_properties(nearest_neighbours_avx512.cc TARGET_DIRECTORY g3ar_features
                              PROPERTIES COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vnni;-Wno-maybe-uninitialized")
  set_source_files_properties(nearest_neighbours_avx512bw.cc TARGET_DIRECTORY g3ar_features
                              PROPERTIES COMPILE_OPTIONS "-mavx512f;-mavx512bw;-Wno-maybe-uninitialized")
  set_source_files_properties(nearest_neighbours_avx2.cc TARGET_DIRECTORY g3ar_features
                              PROPERTIES COMPILE_OPTIONS "-mavx2")
  set_source_files_properties(nearest_neighbours.cc TARGET_DIRECTORY g3ar_features
                              PROPERTIES COMPILE_DEFINITIONS G3AR_HAVE_QUANTIZED_KERNELS)
endif()
