#!/usr/bin/env bash
# Fuzzes the readers with libFuzzer (clang-14): builds build-fuzz/ (-DTSPLINEMM_FUZZ=ON) and runs
# each target for SECONDS (default 600), nice'd, one after another.
#   bash scripts/fuzz.sh [SECONDS] [TARGET ...]     targets: obj ply stl landmarks model
# The working corpus grows in build-fuzz/corpus/<target>/ (seeded from
# tests/fuzz_corpus/<target>/, which libFuzzer only reads); a crash, leak, timeout or oversized
# allocation stops the target and is written to build-fuzz/artifacts/<target>/. Copy every
# reproducer into tests/fuzz_corpus/<target>/ (the replay test in
# native/tests/test_fuzz_corpus.cpp then keeps it fixed). Logs: build-fuzz/logs/.
set -euo pipefail
cd "$(dirname "$0")/.."

SECONDS_PER_TARGET=${1:-600}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(obj ply stl landmarks model)

# clang-14 with its libFuzzer and sanitizer runtimes and OpenMP (Debian 12); installed if missing,
# as scripts/setup.sh does for the main build. CI does not fuzz, so setup.sh leaves them out.
source scripts/ensure_packages.sh
ensure_packages clang-14 libclang-rt-14-dev libomp-14-dev

if [ ! -f build-fuzz/build.ninja ]; then
  cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_CXX_COMPILER=clang++-14 -DPython_EXECUTABLE=/usr/bin/python3 -DTSPLINEMM_FUZZ=ON
fi
nice -n 10 cmake --build build-fuzz -j2 --target fuzz_targets

export UBSAN_OPTIONS=print_stacktrace=1
status=0
for target in "${TARGETS[@]}"; do
  mkdir -p "build-fuzz/corpus/$target" "build-fuzz/artifacts/$target" build-fuzz/logs
  log="build-fuzz/logs/$target.log"
  echo "fuzz_$target: ${SECONDS_PER_TARGET}s, log $log"
  # 512 MB for one allocation is far beyond anything a few-KB input may ask for; 10 s per input
  # catches quadratic blow-ups.
  if ! nice -n 10 "build-fuzz/fuzz/fuzz_$target" -max_total_time="$SECONDS_PER_TARGET" \
      -timeout=10 -malloc_limit_mb=512 -rss_limit_mb=2048 -print_final_stats=1 \
      -dict="native/fuzz/$target.dict" -artifact_prefix="build-fuzz/artifacts/$target/" \
      "build-fuzz/corpus/$target" "tests/fuzz_corpus/$target" > "$log" 2>&1; then
    echo "fuzz_$target: FINDING, see $log and build-fuzz/artifacts/$target/"
    status=1
  fi
  grep -E "^(stat::number_of_executed_units|stat::peak_rss_mb)|^Done " "$log" || true
  echo "corpus: $(ls "build-fuzz/corpus/$target" | wc -l) files"
done
exit $status
