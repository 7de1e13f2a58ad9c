# Benchmarks print their figures; they are never timed asserts. Run them with scripts/bench.sh.
find_package(benchmark REQUIRED)
foreach(dir petri kinematics design can canopen api cell journal dds)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
