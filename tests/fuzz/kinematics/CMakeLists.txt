# Fuzz targets of the kinematics loaders: the module catalog (kinematics_fuzz_catalog) and the
# assembly against the bundled catalog (kinematics_fuzz_assembly).
foreach(target catalog assembly)
  cellvisor_fuzz_target(kinematics_fuzz_${target} SOURCE fuzz_${target}.cpp
    CORPUS ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/kinematics_${target} LIBS cellvisor::kinematics)
endforeach()
