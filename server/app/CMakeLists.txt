find_package(CLI11 CONFIG REQUIRED)
find_package(spdlog REQUIRED)
add_executable(cellvisord cellvisord.cpp progress.cpp check.cpp reload.cpp tokens_file.cpp describe.cpp)
target_link_libraries(cellvisord PRIVATE cellvisor::api cellvisor::supervisor cellvisor::cell
  cellvisor::plugin_host cellvisor::journal cellvisor::bus cellvisor::devhost CLI11::CLI11 spdlog::spdlog)
target_compile_definitions(cellvisord PRIVATE CELLVISOR_VERSION="${PROJECT_VERSION}"
  CELLVISOR_WEB_REL_DIR="${CELLVISOR_WEB_INSTALL_DIR}")
cellvisor_warnings(cellvisord)
install(TARGETS cellvisord RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
