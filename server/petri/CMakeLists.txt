# The Petri-net engine: pure (no I/O besides the PNML reader and writer), a value type the
# supervisor drives, and the analysis that proves a cell's net sound before it moves.
find_package(pugixml 1.11 REQUIRED)
cellvisor_add_library(petri
  src/net.cpp
  src/state_space.cpp
  src/symmetry.cpp
  src/coverability.cpp
  src/structure.cpp
  src/analysis.cpp
  src/report.cpp
  src/pnml.cpp
  src/property.cpp
  src/mcc.cpp)
target_compile_features(cellvisor_petri PUBLIC cxx_std_20)
target_link_libraries(cellvisor_petri PUBLIC nlohmann_json::nlohmann_json PRIVATE cellvisor::sdk pugixml::pugixml)

# Coverage instrumentation for the libFuzzer target in tests/fuzz/petri (clang only; the
# CELLVISOR_FUZZ option is declared in sdk/can).
if(CELLVISOR_FUZZ AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  target_compile_options(cellvisor_petri PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
endif()
