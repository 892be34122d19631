cmake_minimum_required(VERSION 3.18)
project(tsplinemm VERSION 0.1.0 LANGUAGES CXX)

# Build against the Python that Debian's Blender 3.4 embeds (3.11): pass -DPython_EXECUTABLE=/usr/bin/python3.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(TSPLINEMM_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
if(TSPLINEMM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# libFuzzer targets for every reader (native/fuzz). Everything they link is built with coverage
# instrumentation, ASan and UBSan, and with assertions on (Eigen's shape checks catch misuse).
option(TSPLINEMM_FUZZ "Build only the readers' libFuzzer targets (clang)" OFF)
if(TSPLINEMM_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TSPLINEMM_FUZZ needs clang's libFuzzer: configure with "
                        "-DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined -UNDEBUG)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(Python 3.11 EXACT REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nanoflann CONFIG REQUIRED)
find_package(tinyobjloader CONFIG REQUIRED)
find_package(nlohmann_json CONFIG REQUIRED)
find_package(PNG REQUIRED)
find_package(TinyGLTF CONFIG REQUIRED)  # glTF 2.0 output (io/gltf)
# Debian's OpenSubdivConfig.cmake names a static library the package does not ship, so find the
# shared one directly. OpenSubdiv is only the test oracle for regular B-spline patches.
find_library(OSD_CPU_LIBRARY osdCPU)
find_path(OSD_INCLUDE_DIR opensubdiv/far/patchTableFactory.h)

# One library per layer (docs/architecture.md): a layer links only the layers below it, and
# scripts/check_layers.py (run by every build, target check_layers) fails the build when a file
# includes a header of a layer it may not use. New .cpp files in a layer's folder are picked up.
function(tsplinemm_layer name)
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/native/src/${name}/*.cpp)
  add_library(tsplinemm_${name} STATIC ${sources})
  target_include_directories(tsplinemm_${name} PUBLIC ${CMAKE_SOURCE_DIR}/native/include)
  target_link_libraries(tsplinemm_${name} PUBLIC tsplinemm_core ${ARGN})
  target_compile_options(tsplinemm_${name} PRIVATE -Wall -Wextra -Wno-unused-parameter)
endfunction()
# core/: errors, timing, the iBUG landmark numbering, small statistics (headers only).
add_library(tsplinemm_core INTERFACE)
target_include_directories(tsplinemm_core INTERFACE ${CMAKE_SOURCE_DIR}/native/include)
target_link_libraries(tsplinemm_core INTERFACE Eigen3::Eigen OpenMP::OpenMP_CXX)
target_compile_definitions(tsplinemm_core INTERFACE TSPLINEMM_VERSION="${PROJECT_VERSION}")
tsplinemm_layer(spline)
tsplinemm_layer(param)
tsplinemm_layer(geometry nanoflann::nanoflann)
if(TSPLINEMM_FUZZ)
  # An instrumented tinyobjloader, so the OBJ fuzzer sees inside the parser.
  add_library(tsplinemm_tinyobjloader STATIC ${CMAKE_SOURCE_DIR}/native/fuzz/tinyobjloader_impl.cpp)
  target_compile_definitions(tsplinemm_tinyobjloader PUBLIC TINYOBJLOADER_USE_DOUBLE)
  tsplinemm_layer(io tsplinemm_tinyobjloader PNG::PNG TinyGLTF::TinyGLTF)
else()
  tsplinemm_layer(io tinyobjloader::tinyobjloader_double PNG::PNG TinyGLTF::TinyGLTF)
endif()
tsplinemm_layer(model tsplinemm_spline tsplinemm_param tsplinemm_io nlohmann_json::nlohmann_json)
tsplinemm_layer(registration tsplinemm_geometry)
# texture/: the scan's colour baked onto a mesh's UV layout (texture/bake_texture.h).
tsplinemm_layer(texture tsplinemm_geometry tsplinemm_io)
# transfer/: any mesh bound to a surface and the surface's keys written on it (docs/key_transfer.md).
tsplinemm_layer(transfer tsplinemm_geometry)
tsplinemm_layer(fit tsplinemm_model tsplinemm_registration tsplinemm_geometry)
# JSON forms of the fit's typed options and report (the CLI's files, the bindings' dicts).
tsplinemm_layer(json tsplinemm_fit nlohmann_json::nlohmann_json)
# One fit's files and the batch's scan list (what fit, fit-batch and the Dask entry write).
tsplinemm_layer(batch tsplinemm_json tsplinemm_texture tsplinemm_transfer)
add_library(tsplinemm_all INTERFACE)
target_link_libraries(tsplinemm_all INTERFACE tsplinemm_batch tsplinemm_transfer tsplinemm_texture tsplinemm_json tsplinemm_fit tsplinemm_registration tsplinemm_geometry
                                              tsplinemm_model tsplinemm_io tsplinemm_param
                                              tsplinemm_spline)
add_custom_target(check_layers ALL
  COMMAND ${Python_EXECUTABLE} ${CMAKE_SOURCE_DIR}/scripts/check_layers.py ${CMAKE_SOURCE_DIR}/native
  COMMENT "Checking that each layer includes only the layers below it")

if(TSPLINEMM_FUZZ)
  add_subdirectory(native/fuzz)
  return()  # a fuzz build holds the libraries and the fuzz targets only
endif()

file(GLOB TSPLINEMM_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/native/cli/*.cpp)
add_executable(tsplinemm ${TSPLINEMM_CLI_SOURCES})
target_link_libraries(tsplinemm PRIVATE tsplinemm_all CLI11::CLI11 nlohmann_json::nlohmann_json)
# One translation unit for the subcommands: CLI11 2.1 is header-only and costs ~8 s of compiling
# per file that includes it (a third of a clean build's CPU time went to the CLI's 7 files).
set_target_properties(tsplinemm PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}
                                           UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)

file(GLOB TSPLINEMM_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/native/python/*.cpp)
# NO_EXTRAS: without pybind11's link-time optimisation, whose serial link step took ~35 s of a
# clean build; the bindings are thin (the numerical code is in the layers, built without it).
pybind11_add_module(_tsplinemm NO_EXTRAS ${TSPLINEMM_PY_SOURCES})
target_link_libraries(_tsplinemm PRIVATE tsplinemm_all)
set_target_properties(_tsplinemm PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

enable_testing()
find_package(GTest CONFIG QUIET)
if(GTest_FOUND)
  file(GLOB TSPLINEMM_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/native/tests/*.cpp)
  add_executable(tsplinemm_tests ${TSPLINEMM_TEST_SOURCES})
  target_link_libraries(tsplinemm_tests PRIVATE tsplinemm_all GTest::gtest_main)
  # test_fuzz_corpus.cpp replays tests/fuzz_corpus/ from the source tree.
  target_compile_definitions(tsplinemm_tests PRIVATE TSPLINEMM_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  if(OSD_CPU_LIBRARY AND OSD_INCLUDE_DIR)
    target_link_libraries(tsplinemm_tests PRIVATE ${OSD_CPU_LIBRARY})
    target_include_directories(tsplinemm_tests PRIVATE ${OSD_INCLUDE_DIR})
    target_compile_definitions(tsplinemm_tests PRIVATE TSPLINEMM_HAVE_OPENSUBDIV=1)
  endif()
  include(GoogleTest)
  gtest_discover_tests(tsplinemm_tests DISCOVERY_TIMEOUT 60)
endif()
