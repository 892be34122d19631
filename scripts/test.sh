#!/usr/bin/env bash
# Quick start, step 2: every test (C++ under ctest, then pytest), then the sanitizer run
# (scripts/test_sanitize.sh: the native tests and the module's tests again in an ASan + UBSan
# build, build-asan/; TSPLINEMM_SKIP_SANITIZE=1 skips it). Needs scripts/setup.sh first.
# Extra arguments go to the plain pytest run.
set -euo pipefail
cd "$(dirname "$0")/.."
export CCACHE_BASEDIR="$PWD"  # as in setup.sh
cmake --build build -j"$(nproc)"
ctest --test-dir build --output-on-failure -j"$(nproc)"
/usr/bin/python3 -m pytest -q tests "$@"
if [ "${TSPLINEMM_SKIP_SANITIZE:-0}" != 1 ]; then
  bash scripts/test_sanitize.sh
fi
