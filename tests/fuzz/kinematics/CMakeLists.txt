# Fuzz targets of the kinematics loaders: the module catalog (kinematics_fuzz_catalog) and the
# assembly (kinematics_fuzz_assembly). Every build replays their seed corpora
# (tests/fuzz/corpus/kinematics_catalog, tests/fuzz/corpus/kinematics_assembly) as plain tests;
# with clang and -DCELLVISOR_FUZZ=ON they are also libFuzzer programs, which tests/fuzz/run.sh
# builds and runs.
foreach(target catalog assembly)
  cellvisor_gtest(kinematics_fuzz_${target}_corpus
    SOURCES ${PROJECT_SOURCE_DIR}/tests/fuzz/can/replay_corpus_test.cpp fuzz_${target}.cpp
    LIBS cellvisor::kinematics TIMEOUT 120 LABELS fuzz)
  target_compile_definitions(kinematics_fuzz_${target}_corpus PRIVATE
    CELLVISOR_FUZZ_CORPUS="${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/kinematics_${target}")
  if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    add_executable(kinematics_fuzz_${target} fuzz_${target}.cpp)
    target_link_libraries(kinematics_fuzz_${target} PRIVATE cellvisor::kinematics)
    target_compile_definitions(kinematics_fuzz_${target} PRIVATE CELLVISOR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    target_compile_options(kinematics_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(kinematics_fuzz_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    cellvisor_warnings(kinematics_fuzz_${target})
    target_compile_options(kinematics_fuzz_${target} PRIVATE -Wno-unknown-warning-option)
  endif()
endforeach()
