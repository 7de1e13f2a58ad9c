add_library(cellvisor_cell src/json_schema.cpp src/diagnostic.cpp src/cell_loader.cpp
  src/device_settings.cpp)
add_library(cellvisor::cell ALIAS cellvisor_cell)
target_include_directories(cellvisor_cell PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(cellvisor_cell PUBLIC cellvisor::sdk cellvisor::petri)
target_compile_definitions(cellvisor_cell PRIVATE
  VALIJSON_USE_EXCEPTIONS=1)
cellvisor_warnings(cellvisor_cell)
# The cell schema is compiled in, so an installed cellvisord needs no data file to validate.
file(READ ${PROJECT_SOURCE_DIR}/cells/cell.schema.json CELL_SCHEMA_TEXT)
configure_file(src/cell_schema.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/cell_schema.cpp @ONLY)
target_sources(cellvisor_cell PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/cell_schema.cpp)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cells/cell.schema.json)
