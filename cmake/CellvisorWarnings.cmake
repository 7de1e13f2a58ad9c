# cellvisor_warnings(target): the project's warning set, errors when CELLVISOR_WERROR is on.
function(cellvisor_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic
    $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local> $<$<CXX_COMPILER_ID:Clang>:-Wshadow>
    -Wnon-virtual-dtor -Wcast-align -Woverloaded-virtual -Wimplicit-fallthrough)
  if(CELLVISOR_SANITIZE)
    # GCC 12 reports false maybe-uninitialized warnings inside std::regex and std::variant
    # when instrumented for ASan.
    target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized)
  endif()
  if(CELLVISOR_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# cellvisor_add_plugin(name [NO_INSTALL] SOURCES...): a device plugin as a MODULE library
# against the SDK only, with default visibility so that it shares Boost.Asio's per-thread state
# with the program that loads it (sdk/include/cellvisor/plugin.hpp).
function(cellvisor_add_plugin name)
  cmake_parse_arguments(A "NO_INSTALL" "" "" ${ARGN})
  add_library(${name} MODULE ${A_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE cellvisor::sdk)
  set_target_properties(${name} PROPERTIES PREFIX "" OUTPUT_NAME "cellvisor_${name}"
    LIBRARY_OUTPUT_DIRECTORY ${CELLVISOR_PLUGIN_OUTPUT_DIR})
  cellvisor_warnings(${name})
  if(NOT A_NO_INSTALL)
    install(TARGETS ${name} LIBRARY DESTINATION ${CELLVISOR_PLUGIN_INSTALL_DIR})
    set_property(GLOBAL APPEND PROPERTY CELLVISOR_PRODUCT_TARGETS ${name})
  endif()
endfunction()

# cellvisor_add_library(part SOURCES...): the static library cellvisor_<part>, alias
# cellvisor::<part>, with its headers in include/, the project's warnings, and installed and
# exported for plugin authors. Callers add their own target_link_libraries.
function(cellvisor_add_library part)
  add_library(cellvisor_${part} STATIC ${ARGN})
  add_library(cellvisor::${part} ALIAS cellvisor_${part})
  set_target_properties(cellvisor_${part} PROPERTIES EXPORT_NAME ${part})
  target_include_directories(cellvisor_${part} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  cellvisor_warnings(cellvisor_${part})
  install(TARGETS cellvisor_${part} EXPORT cellvisorTargets)
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endfunction()
