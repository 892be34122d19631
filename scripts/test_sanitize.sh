#!/usr/bin/env bash
# The sanitizer run (scripts/test.sh runs it after the plain tests): an AddressSanitizer +
# UndefinedBehaviorSanitizer build in build-asan/ (gcc, -DTSPLINEMM_SANITIZE=ON), its native tests
# under ctest (with leak checking; they include the fuzz-corpus replay and the model-file safety
# tests), then the module's pytest suite against the ASan module: tests/spline, io, model, fit.
# tests/blender is left out: Blender's own Python cannot load an ASan-built module.
# Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
# As in setup.sh; the prefix map keeps the clone's path out of the debug info, so that ccache
# need not hash the build folder either.
export CCACHE_BASEDIR="$PWD"

# -g1 (line tables) is enough for sanitizer stacks and builds much faster than full -g.
cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG -fdebug-prefix-map=$PWD=." \
  -DPython_EXECUTABLE=/usr/bin/python3 -DTSPLINEMM_SANITIZE=ON > /dev/null
cmake --build build-asan -j"$(nproc)"

# Any report fails the run (the build adds -fno-sanitize-recover=undefined), with a stack.
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ASAN_OPTIONS=detect_leaks=1 ctest --test-dir build-asan --output-on-failure -j"$(nproc)"

# Its own temporary and cache folders: scripts/test.sh runs it beside the plain pytest run.
# Python itself is not instrumented, so the ASan runtime must be loaded first, and libstdc++ with
# it (else ASan cannot find __cxa_throw and every C++ exception aborts). CPython does not free
# everything at exit, so leak checking is off here.
# Under ASan the suite takes about 3x as long; the slowest accuracy comparisons and the CLI's
# huge-pages restart (three CLI fits) are left out here (each runs code the remaining tests run
# too: the fit pipeline for every method, model building, the CLI), and so are the landmark-free
# fits of whole lip-hole and other-unit scans (test_align.py tests the unit choice under ASan on
# the alignment itself), the two fits over every axis convention of meshes and point clouds and
# the scan facing the other way (the CLI's axis search still runs each candidate's alignment
# here), the comparison of two separations on jaw-open scans (the separation with its contour-gap
# term runs in test_separation_changes_only_the_split_and_stays_consistent and in the native
# SeparateIdentity tests) and the CLI's --detail-rounds pair of fits; the fits from several
# threads at once (ASan does not see races), the point budget's subsampling with its baseline
# fit, the scan missing one side and the CLI's --mirror-weight pair (the mirrored targets run in
# every fit); the flattening of ICT's face area (every model build here runs the same ARAP on it) and the
# separation's with/without comparison (the separation runs in every fit with expressions, e.g.
# the jaw-start fits, and in the native SeparateIdentity tests); and the smile start's choice of
# sides, with a model of both smiles built for it (the smile start runs in
# test_landmark_free_fit_starts_with_the_scans_smile); and the crease bound's comparison over three
# scanner-like scans (its functions run in the native FitCreaseTargets tests, its gating in
# test_only_targets_on_long_edges_are_bounded_and_a_point_cloud_has_none); and the lip seam's
# comparison over three scanner-like scans with the default model built for it (its function runs
# in the native FitCreaseTargets tests, its gating in
# test_only_pairs_on_long_edges_are_dropped_and_a_point_cloud_has_none). The plain run keeps them
# all.
SLOW_TESTS=(
  test_expression_scan_separates_identity
  test_inside_out_and_non_manifold_meshes_fit
  test_extreme_coordinates_fit_like_millimetres
  test_triangle_soup_is_welded
  test_ict_face_area_spline_fit_beats_lscm
  test_area_aware_parameterisation_beats_lscm
  test_narrow_region_builds
  test_cli_restarts_on_huge_pages_with_the_same_fit
  test_landmark_free_fit_of_a_smiling_face_with_a_hole_between_the_lips
  test_landmark_free_scan_in_other_units_fits_like_millimetres
  test_scans_in_other_axis_conventions
  test_point_clouds_in_other_axis_conventions
  test_a_scan_facing_the_other_way_is_found_from_its_front
  test_neutral_face_has_its_mouth_closed
  test_cli_detail_rounds_sets_algorithm_2s_rounds
  test_one_fitter_fits_from_several_threads_at_once
  test_large_point_clouds_are_subsampled_to_the_budget
  test_a_scan_missing_one_side_gets_it_from_the_other
  test_cli_mirror_weight_turns_the_mirrored_targets_off
  test_ict_face_area_is_flattened_without_folds
  test_separation_changes_only_the_split_and_stays_consistent
  test_landmark_free_smile_start_takes_the_scans_sides
  test_the_inner_eye_corners_stay_behind_the_bridge
  test_the_mouth_stays_behind_the_triangles_across_the_lips
)
SLOW=$(printf ' or %s' "${SLOW_TESTS[@]}")
SLOW=${SLOW# or }
LD_PRELOAD="$(gcc -print-file-name=libasan.so) $(gcc -print-file-name=libstdc++.so)" \
  ASAN_OPTIONS=detect_leaks=0 TSPLINEMM_BUILD_DIR=build-asan \
  /usr/bin/python3 -m pytest -q --basetemp build-asan/pytest-tmp -o cache_dir=build-asan/pytest-cache \
  -k "not ($SLOW)" tests/spline tests/io tests/model tests/fit "$@"
