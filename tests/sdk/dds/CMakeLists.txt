if(NOT TARGET cellvisor_dds)
  return()
endif()
find_package(fastcdr CONFIG REQUIRED)
# fastcdr (Fast DDS's own CDR library) is the independent reference for Reading's bytes.
cellvisor_gtest(dds_test SOURCES dds_test.cpp LIBS cellvisor::dds fastcdr TIMEOUT 120)
add_dependencies(dds_test cellvisor-dds)
# Fast DDS 2.9 deletes its own statistics writers through a pointer of another size (ASan's
# new-delete-type-mismatch, inside libfastrtps); the rest of what ASan checks stays on.
set_property(TEST dds_test PROPERTY ENVIRONMENT_MODIFICATION "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
