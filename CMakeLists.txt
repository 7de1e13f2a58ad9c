cmake_minimum_required(VERSION 3.25)
project(cellvisor VERSION 0.1.0 LANGUAGES CXX C
        DESCRIPTION "Supervisor for rapidly reconfigurable robotic workcells")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(CELLVISOR_WERROR "Treat warnings as errors" ON)
option(CELLVISOR_BUILD_TESTS "Build the tests" ON)
option(CELLVISOR_BUILD_BENCH "Build the benchmarks" ON)
option(CELLVISOR_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

include(GNUInstallDirs)
include(cmake/CellvisorWarnings.cmake)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
# Plugins built in this tree land next to each other so the daemon finds them without install.
# The build tree mirrors the install layout (bin/, <libdir>/cellvisor/plugins/), so cellvisord
# finds its plugins relative to itself in both.
set(CELLVISOR_PLUGIN_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/cellvisor/plugins)
set(CELLVISOR_PLUGIN_OUTPUT_DIR ${CMAKE_BINARY_DIR}/${CELLVISOR_PLUGIN_INSTALL_DIR})
# The dashboard's files, at share/cellvisor/web in the install prefix and the build tree alike.
set(CELLVISOR_WEB_INSTALL_DIR ${CMAKE_INSTALL_DATADIR}/cellvisor/web)

find_package(Threads REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Boost 1.74 REQUIRED)

if(CELLVISOR_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

add_subdirectory(sdk)
add_subdirectory(server)
add_subdirectory(plugins)
add_subdirectory(web)

# What scripts/demo.sh builds: the daemon, its client, the tools, the plugins and the dashboard;
# the tests and benchmarks build with everything else.
add_custom_target(cellvisor_product)
get_property(product_plugins GLOBAL PROPERTY CELLVISOR_PRODUCT_TARGETS)
foreach(t cellvisord cellctl cellvisor-canhub cellvisor-co cellvisor-drive-sim cellvisor-kin cellvisor-dds
          cellvisor_web ${product_plugins})
  if(TARGET ${t})
    add_dependencies(cellvisor_product ${t})
  endif()
endforeach()

if(CELLVISOR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

install(DIRECTORY cells/ DESTINATION ${CMAKE_INSTALL_DATADIR}/cellvisor/cells)

include(CMakePackageConfigHelpers)
# The installed package asks for Fast DDS only when cellvisor::dds was built.
if(TARGET cellvisor_dds)
  set(CELLVISOR_HAVE_DDS TRUE)
else()
  set(CELLVISOR_HAVE_DDS FALSE)
endif()
configure_package_config_file(cmake/cellvisorConfig.cmake.in
  ${CMAKE_BINARY_DIR}/cellvisorConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cellvisor)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/cellvisorConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/cellvisorConfig.cmake ${CMAKE_BINARY_DIR}/cellvisorConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cellvisor)
install(EXPORT cellvisorTargets NAMESPACE cellvisor::
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cellvisor)
