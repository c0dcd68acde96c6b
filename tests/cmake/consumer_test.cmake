# Installs the g3ar build at G3AR_BUILD_DIR into a fresh prefix, then builds and runs
# examples/cpp_consumer against it with nothing but CMAKE_PREFIX_PATH.
file(REMOVE_RECURSE ${WORK_DIR})
set(prefix ${WORK_DIR}/prefix)

function(run_step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE result OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT result EQUAL 0)
    message(FATAL_ERROR "step failed (${result}): ${ARGN}\n${out}\n${err}")
  endif()
  set(step_output "${out}" PARENT_SCOPE)
endfunction()

run_step(${CMAKE_COMMAND} --install ${G3AR_BUILD_DIR} --prefix ${prefix} --component devel)
if(NOT EXISTS ${prefix}/lib/cmake/g3ar/g3arConfig.cmake AND
   NOT EXISTS ${prefix}/lib64/cmake/g3ar/g3arConfig.cmake)
  message(FATAL_ERROR "install did not produce g3arConfig.cmake under ${prefix}")
endif()
# The exported targets name their third-party libraries by target or name, never by this
# machine's paths (the consumer's system keeps them elsewhere): METIS is g3ar::metis.
file(GLOB target_files ${prefix}/lib*/cmake/g3ar/g3arTargets*.cmake)
foreach(target_file IN LISTS target_files)
  file(READ ${target_file} content)
  if(content MATCHES "[^ \"]*libmetis[^ \";]*")
    message(FATAL_ERROR "${target_file} links METIS by path (${CMAKE_MATCH_0}), not as g3ar::metis")
  endif()
endforeach()
run_step(${CMAKE_COMMAND} -S ${CONSUMER_SOURCE_DIR} -B ${WORK_DIR}/build -G ${GENERATOR}
         -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release)
run_step(${CMAKE_COMMAND} --build ${WORK_DIR}/build)
run_step(${WORK_DIR}/build/g3ar_consumer)
message(STATUS "${step_output}")
if(NOT step_output MATCHES "consumer: ok")
  message(FATAL_ERROR "g3ar_consumer did not report success:\n${step_output}")
endif()
# Built with the TorchScript backbone: the installed package exports g3ar::g3ar_torch too.
if(WITH_TORCH)
  if(NOT EXISTS ${WORK_DIR}/build/g3ar_torch_consumer)
    message(FATAL_ERROR "g3ar was built with torch, but the installed package has no g3ar::g3ar_torch")
  endif()
  run_step(${WORK_DIR}/build/g3ar_torch_consumer)
  message(STATUS "${step_output}")
  if(NOT step_output MATCHES "torch consumer: ok")
    message(FATAL_ERROR "g3ar_torch_consumer did not report success:\n${step_output}")
  endif()
endif()
