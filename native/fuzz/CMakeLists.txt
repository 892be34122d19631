# libFuzzer targets, one per reader (configured only with -DTSPLINEMM_FUZZ=ON and clang; see
# docs/reliability.md and scripts/fuzz.sh). Binaries go to <build>/fuzz/.
file(GLOB TSPLINEMM_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
add_custom_target(fuzz_targets)
foreach(source ${TSPLINEMM_FUZZ_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE tsplinemm_model tsplinemm_io tsplinemm_spline)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(fuzz_targets ${name})
endforeach()
