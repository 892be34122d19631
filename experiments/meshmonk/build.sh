#!/bin/bash
# Builds experiments/meshmonk/register.cpp against a MeshMonk source tree, as MeshMonk's own CMake
# builds its library (Release, C++20, no OpenMP: its sources have none), with Debian's Eigen,
# nanoflann and OpenMesh (apt-get install libeigen3-dev libnanoflann-dev libopenmesh-dev):
#
#   MESHMONK_SRC=path/to/meshmonk bash experiments/meshmonk/build.sh OUT_DIR
#
# MESHMONK_SRC is a checkout of https://github.com/TheWebMonks/meshmonk (its library/include and
# library/src); MESHMONK_INCLUDES adds include folders (e.g. its vendored tl/expected.hpp).
# Writes OUT_DIR/register. docs/benchmarks.md#against-meshmonk has the runs.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
src=${MESHMONK_SRC:?set MESHMONK_SRC to a MeshMonk checkout (its library/ folder inside)}
out=${1:?usage: MESHMONK_SRC=DIR build.sh OUT_DIR}
[ -d "$src/library/src" ] || { echo "build.sh: no library/src in $src" >&2; exit 1; }
mkdir -p "$out/obj"
flags=(-std=c++20 -O3 -DNDEBUG -march=x86-64)
includes=(-I"$src/library/include" -I"$src/library/src" -I/usr/include/eigen3)
for extra in ${MESHMONK_INCLUDES:-}; do includes+=(-I"$extra"); done
objects=()
for f in "$src"/library/src/*.cpp; do
  o="$out/obj/$(basename "${f%.cpp}").o"
  g++ "${flags[@]}" "${includes[@]}" -c "$f" -o "$o"
  objects+=("$o")
done
g++ "${flags[@]}" "${includes[@]}" "$here/register.cpp" "${objects[@]}" -lOpenMeshTools -lOpenMeshCore \
  -o "$out/register"
echo "$out/register"
