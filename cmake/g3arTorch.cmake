# libtorch from the torch wheel of a Python environment (docs/toolchain.md), so TorchScript files
# saved by the user's torch 2.x load and a Python process shares one libtorch with `import torch`.
# Defines the imported targets g3ar_torch::c10 and g3ar_torch::torch_cpu and G3AR_TORCH_LIB_DIR.
# Only the CPU libraries are linked: a CUDA wheel's libtorch_cuda.so is loaded at run time when
# a CUDA device is asked for, so building needs no CUDA toolkit and links no system CUDA.
set(G3AR_TORCH_PYTHON "" CACHE FILEPATH
    "Python whose torch provides libtorch (default: Python3_EXECUTABLE, else python3 on PATH)")
set(_g3ar_torch_python "${G3AR_TORCH_PYTHON}")
if(NOT _g3ar_torch_python AND Python3_EXECUTABLE)
  set(_g3ar_torch_python "${Python3_EXECUTABLE}")
endif()
if(NOT _g3ar_torch_python)
  find_program(_g3ar_torch_python NAMES python3 python REQUIRED)
endif()
execute_process(
  COMMAND "${_g3ar_torch_python}" -c
          "import os, torch; print(os.path.dirname(torch.__file__)); print(torch.__version__); print(int(torch._C._GLIBCXX_USE_CXX11_ABI))"
  OUTPUT_VARIABLE _g3ar_torch_info ERROR_VARIABLE _g3ar_torch_error RESULT_VARIABLE _g3ar_torch_rc
  OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _g3ar_torch_rc EQUAL 0)
  message(FATAL_ERROR "G3AR_WITH_TORCH=ON needs torch importable from ${_g3ar_torch_python} "
                      "(pip install torch, or set G3AR_TORCH_PYTHON): ${_g3ar_torch_error}")
endif()
string(REPLACE "\n" ";" _g3ar_torch_info "${_g3ar_torch_info}")
list(GET _g3ar_torch_info 0 _g3ar_torch_dir)
list(GET _g3ar_torch_info 1 G3AR_TORCH_VERSION)
list(GET _g3ar_torch_info 2 _g3ar_torch_abi)
if(NOT _g3ar_torch_abi EQUAL 1)
  message(FATAL_ERROR "torch ${G3AR_TORCH_VERSION} at ${_g3ar_torch_dir} uses the pre-C++11 ABI; g3ar needs a "
                      "torch built with _GLIBCXX_USE_CXX11_ABI=1 (the PyPI wheels since torch 2.7)")
endif()
set(G3AR_TORCH_LIB_DIR "${_g3ar_torch_dir}/lib")
foreach(lib c10 torch_cpu)
  if(NOT EXISTS "${G3AR_TORCH_LIB_DIR}/lib${lib}.so")
    message(FATAL_ERROR "torch at ${_g3ar_torch_dir} has no lib/lib${lib}.so")
  endif()
  add_library(g3ar_torch::${lib} SHARED IMPORTED)
  set_target_properties(g3ar_torch::${lib} PROPERTIES IMPORTED_LOCATION "${G3AR_TORCH_LIB_DIR}/lib${lib}.so")
endforeach()
set_target_properties(g3ar_torch::torch_cpu PROPERTIES
  INTERFACE_INCLUDE_DIRECTORIES "${_g3ar_torch_dir}/include;${_g3ar_torch_dir}/include/torch/csrc/api/include"
  INTERFACE_LINK_LIBRARIES g3ar_torch::c10)
message(STATUS "g3ar: TorchScript backbone against torch ${G3AR_TORCH_VERSION} (${_g3ar_torch_dir})")
