#!/usr/bin/env bash
# Quick start, step 2: every test (C++ under ctest, then pytest) and the sanitizer run
# (scripts/test_sanitize.sh: the native tests and the module's tests again in an ASan + UBSan
# build, build-asan/; TSPLINEMM_SKIP_SANITIZE=1 skips it). Needs scripts/setup.sh first.
# Extra arguments go to the plain pytest run.
#
# The sanitizer run goes alongside the plain pytest run, its output kept in
# out/test_sanitize.log and printed after: each of the two keeps only ~1.3 of 2 cores busy
# (Python between the fits, single-threaded stretches of a fit), and one after the other they
# took 19.7 of the 21.6 minutes of a fresh-clone run on a 2-core VM.
set -euo pipefail
cd "$(dirname "$0")/.."
export CCACHE_BASEDIR="$PWD"  # as in setup.sh
# The two runs share the cores: OpenMP threads waiting for work sleep instead of spinning on a
# core the other run needs (fresh clone: 11.4-12.4 min against 13.0; 19.7-21.1 CPU-minutes against
# 23.3).
export OMP_WAIT_POLICY=PASSIVE
cmake --build build -j"$(nproc)"
ctest --test-dir build --output-on-failure -j"$(nproc)"

sanitize_pid=
if [ "${TSPLINEMM_SKIP_SANITIZE:-0}" != 1 ]; then
  mkdir -p out
  sanitize_log=out/test_sanitize.log
  # Its own session, so that an interrupted run stops it with everything it started.
  setsid bash scripts/test_sanitize.sh > "$sanitize_log" 2>&1 &
  sanitize_pid=$!
  trap 'kill -- "-$sanitize_pid" 2> /dev/null || true' EXIT
fi

status=0
/usr/bin/python3 -m pytest -q tests "$@" || status=$?

if [ -n "$sanitize_pid" ]; then
  sanitize_status=0
  wait "$sanitize_pid" || sanitize_status=$?
  trap - EXIT
  echo "---- sanitizer run (scripts/test_sanitize.sh; also in $sanitize_log): exit $sanitize_status"
  cat "$sanitize_log"
  if [ "$status" = 0 ]; then status=$sanitize_status; fi
fi
exit "$status"
