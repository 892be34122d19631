#!/usr/bin/env python3
"""Builds the installable Blender add-on zip.

    python3 build_addon.py [--ict DIR] [--model FILE] [--build-dir build] [--out dist] [--no-build]

1. builds the native module (cmake --build BUILD_DIR),
2. bakes the default model: --model FILE, else `BUILD_DIR/tsplinemm build-model --ict DIR`,
3. writes OUT/tsplinemm_blender-<version>.zip holding addon/tsplinemm_blender/ (no caches), the
   compiled module under tsplinemm_blender/native/, the model as tsplinemm_blender/models/default.tsmm
   and the ICT-FaceKit MIT notice (the model is derived from ICT-FaceKit), plus the repository's
   LICENSE (MIT, the add-on's licence; blender_manifest.toml says SPDX:MIT).

Nothing is written into the add-on source folder: the zip is assembled from the sources directly.
"""
import argparse
import ast
import glob
import os
import subprocess
import sys
import tempfile
import time
import zipfile

REPO = os.path.dirname(os.path.abspath(__file__))
ADDON_NAME = "tsplinemm_blender"
ADDON_SRC = os.path.join(REPO, "addon", ADDON_NAME)
DEFAULT_ICT = os.environ.get("TSPLINEMM_ICT_DIR", os.path.join(REPO, "..", "shared", "ict-facekit", "FaceXModel"))
MODULE_GLOB = "_tsplinemm.cpython-*.so"
LICENSE_FILE = os.path.join(REPO, "LICENSE")
ICT_NOTICE_FALLBACK = """ICT-FaceKit (https://github.com/ICT-VGL/ICT-FaceKit)

MIT License

Copyright (c) 2020 USC Institute for Creative Technologies

Permission is hereby granted, free of charge, to any person obtaining a copy
of this software and associated documentation files (the "Software"), to deal
in the Software without restriction, including without limitation the rights
to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
copies of the Software, and to permit persons to whom the Software is
furnished to do so, subject to the following conditions:

The above copyright notice and this permission notice shall be included in all
copies or substantial portions of the Software.

THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
SOFTWARE.
"""


def addon_version(src=ADDON_SRC):
    """'X.Y.Z' from bl_info in the add-on's __init__.py (parsed, not imported: it needs bpy)."""
    tree = ast.parse(open(os.path.join(src, "__init__.py"), encoding="utf-8").read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "bl_info" for t in node.targets):
            info = ast.literal_eval(node.value)
            return ".".join(str(v) for v in info["version"])
    raise SystemExit("bl_info not found in the add-on's __init__.py")


def build_native(build_dir):
    subprocess.run(["cmake", "--build", build_dir, "-j2"], check=True)


def find_module(build_dir):
    found = sorted(glob.glob(os.path.join(build_dir, MODULE_GLOB)))
    if not found:
        raise SystemExit(f"no {MODULE_GLOB} in {build_dir}: build the native module first")
    return check_module(found[0])


def check_module(path):
    """A complete ELF shared object (not one a running linker is still writing)."""
    before = os.stat(path)
    with open(path, "rb") as f:
        magic = f.read(4)
    time.sleep(0.2)
    after = os.stat(path)
    if magic != b"\x7fELF" or (before.st_size, before.st_mtime_ns) != (after.st_size, after.st_mtime_ns):
        raise SystemExit(f"{path} is incomplete or being rebuilt; build again")
    return path


def build_model(build_dir, ict_dir, out, extra_args=()):
    cli = os.path.join(build_dir, "tsplinemm")
    if not os.path.exists(cli):
        raise SystemExit(f"{cli} is missing: build first")
    if not os.path.exists(os.path.join(ict_dir, "generic_neutral_mesh.obj")):
        raise SystemExit(f"ICT-FaceKit FaceXModel folder not found at {ict_dir} (use --ict or --model)")
    subprocess.run([cli, "build-model", "--ict", ict_dir, "--out", out, *extra_args], check=True,
                   stdout=subprocess.DEVNULL)
    return out


def ict_notice(ict_dir):
    for name in ("LICENSE", "LICENSE.txt", "LICENSE.md"):
        for folder in (ict_dir, os.path.dirname(os.path.abspath(ict_dir))):
            path = os.path.join(folder, name)
            if os.path.exists(path):
                return "ICT-FaceKit (https://github.com/ICT-VGL/ICT-FaceKit)\n\n" + open(path, encoding="utf-8").read()
    return ICT_NOTICE_FALLBACK


def addon_files(src=ADDON_SRC):
    """(absolute path, path inside the add-on folder) of the add-on's sources."""
    out = []
    for root, dirs, files in os.walk(src):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
        for name in sorted(files):
            if name.endswith((".pyc", ".pyo", ".zip")) or name.startswith("."):
                continue
            path = os.path.join(root, name)
            out.append((path, os.path.relpath(path, src)))
    return out


def write_zip(out_path, module_path, model_path=None, notice="", src=ADDON_SRC):
    """The add-on zip (atomically: written next to out_path, then renamed)."""
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".zip.part", dir=os.path.dirname(os.path.abspath(out_path)))
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for path, rel in addon_files(src):
                if rel.split(os.sep)[0] in {"native", "models"}:
                    continue  # only what this script puts there
                z.write(path, f"{ADDON_NAME}/{rel}")
            if os.path.exists(LICENSE_FILE):
                z.write(LICENSE_FILE, f"{ADDON_NAME}/LICENSE")
            z.write(module_path, f"{ADDON_NAME}/native/{os.path.basename(module_path)}")
            if model_path:
                z.write(model_path, f"{ADDON_NAME}/models/default.tsmm", compress_type=zipfile.ZIP_DEFLATED)
                z.writestr(f"{ADDON_NAME}/models/ICT-FaceKit-LICENSE.txt", notice or ICT_NOTICE_FALLBACK)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out_path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ict", default=DEFAULT_ICT, help="ICT-FaceKit FaceXModel folder (default: %(default)s)")
    ap.add_argument("--model", help="bake this .tsmm instead of building one from ICT-FaceKit")
    ap.add_argument("--build-dir", default=os.path.join(REPO, "build"))
    ap.add_argument("--out", default=os.path.join(REPO, "dist"), help="output folder (default: dist/)")
    ap.add_argument("--no-build", action="store_true", help="use the module already in --build-dir")
    args = ap.parse_args(argv)
    start = time.time()
    build_dir = os.path.abspath(args.build_dir)
    if not args.no_build:
        build_native(build_dir)
    module = find_module(build_dir)
    with tempfile.TemporaryDirectory() as tmp:
        if args.model:
            model = os.path.abspath(args.model)
            if not os.path.exists(model):
                raise SystemExit(f"model not found: {model}")
        else:
            print(f"building the default model from {args.ict} ...", flush=True)
            model = build_model(build_dir, os.path.abspath(args.ict), os.path.join(tmp, "default.tsmm"))
        out = os.path.join(os.path.abspath(args.out), f"{ADDON_NAME}-{addon_version()}.zip")
        write_zip(out, module, model, ict_notice(os.path.abspath(args.ict)))
    print(f"wrote {out} ({os.path.getsize(out) / 1e6:.1f} MB) in {time.time() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
