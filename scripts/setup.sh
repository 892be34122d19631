#!/usr/bin/env bash
# Quick start, step 1: install what is missing (Debian 12 packages, idempotent), build, and run
# the main job. Safe to run again: packages already installed are not touched.
set -euo pipefail
cd "$(dirname "$0")/.."
# ccache (if installed) hashes paths relative to the clone, so a fresh clone in another folder
# reuses an earlier clone's objects.
export CCACHE_BASEDIR="$PWD"

PACKAGES=(
  cmake ninja-build g++ ccache             # build tools
  libeigen3-dev                            # dense + sparse linear algebra
  pybind11-dev python3-dev python3-numpy   # the Python module (for /usr/bin/python3 and Blender)
  libcli11-dev nlohmann-json3-dev          # command line and JSON output
  libtinyobjloader-dev                     # OBJ reading
  libnanoflann-dev                         # KD-tree closest points
  libpng-dev                               # PNG pictures (shape-unit map, heat maps)
  libtinygltf-dev                          # glTF 2.0 output (fit --out head.glb)
  libstb-dev                               # stb_image: a scan's texture (PNG, JPEG) for bake-texture
  libxxhash-dev                            # XXH64: the model file's checksum (format version 2)
  libosd-dev libgtest-dev                  # OpenSubdiv oracle + C++ tests
  python3-pytest                           # the test suite
  python3-pil                              # a JPEG scan texture in tests/fit/test_texture.py
  python3-scipy                            # scipy.spatial.Delaunay: the scanner-like generated scans (tests/fit/scanner.py)
  python3-distributed                      # Dask: fit-batch lists on a cluster (python/tsplinemm_dask, docs/batches.md)
  blender                                  # the add-on and its background-mode tests
  xvfb xauth                               # a virtual X display (xvfb-run) for the add-on test in a real window
)
source scripts/ensure_packages.sh
ensure_packages "${PACKAGES[@]}"
# Node.js and npm run the Khronos glTF Validator in the tests: the machine's own when it has them
# (a Node.js that bundles npm conflicts with Debian's npm package), else Debian's.
command -v node > /dev/null || ensure_packages nodejs
command -v npm > /dev/null || ensure_packages npm

# The Khronos glTF Validator (npm), in a project-local folder, for the tests' .glb checks; kept
# when already there (offline machines), and the tests skip it when it could not be installed.
if [ ! -f tools/node/node_modules/gltf-validator/package.json ]; then
  npm install --prefix tools/node --no-audit --no-fund gltf-validator ||
    echo "setup.sh: gltf-validator not installed (no npm registry?): the .glb checks will skip"
fi

cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython_EXECUTABLE=/usr/bin/python3
cmake --build build -j"$(nproc)"

# The main job: build the default model from ICT-FaceKit, fit a generated scan and the MeshMonk
# demo scan with the command line, build the add-on zip, then in background Blender add a face,
# fit it to a generated scan, export shape keys, save a .blend and render a PNG (all in out/ and
# dist/).
mkdir -p out
./build/tsplinemm build-model --out out/model.tsmm > out/model_build.json
/usr/bin/python3 scripts/demo.py --model out/model.tsmm
/usr/bin/python3 build_addon.py --no-build --model out/model.tsmm
blender -b --factory-startup --python-exit-code 1 --python blend_samples/make_samples.py -- \
  --model out/model.tsmm --out out/tsplinemm_sample.blend --render out/tsplinemm_sample.png
