target_sources(g3ar PRIVATE
  feature_store.cc
  sift_matcher.cc)
# The descriptor product also built for AVX2 + FMA, chosen at run time on CPUs that have them.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_sources(g3ar PRIVATE descriptor_products_avx2.cc)
  set_source_files_properties(descriptor_products_avx2.cc TARGET_DIRECTORY g3ar
                              PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
endif()
