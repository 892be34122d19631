#!/usr/bin/env python3
"""Fails when a native source file includes a header of a layer it may not use.

    check_layers.py NATIVE_DIR

Each layer is a folder of native/include/tsplinemm/ and native/src/ and a library in the build
(docs/architecture.md draws them). A layer may include its own headers and those of the layers
listed for it below; the programs on top (cli/, python/, tests/, fuzz/) may include any layer.
Prints one line per offending include and exits 1; run by every build (target check_layers).
"""
import re
import sys
from pathlib import Path

# layer -> the layers it may include (besides itself). Keep in step with CMakeLists.txt.
ALLOWED = {
    "core": set(),
    "spline": {"core"},
    "param": {"core"},
    "geometry": {"core"},
    "io": {"core"},
    "model": {"core", "spline", "param", "io"},
    "registration": {"core", "geometry"},
    "texture": {"core", "geometry", "io"},
    "transfer": {"core", "geometry"},
    "fit": {"core", "geometry", "registration", "spline", "model", "io"},
    "json": {"core", "geometry", "registration", "spline", "model", "io", "fit"},
    "batch": {"core", "geometry", "registration", "spline", "model", "io", "fit", "json", "texture",
              "transfer"},
}
INCLUDE = re.compile(r'^\s*#\s*include\s*"tsplinemm/([a-z_]+)/[^"]+"', re.M)


def layer_files(native):
    """(layer, path) for every header and source file of every layer."""
    for layer in ALLOWED:
        for folder in (native / "include" / "tsplinemm" / layer, native / "src" / layer):
            for path in sorted(folder.rglob("*")):
                if path.suffix in (".h", ".hpp", ".cpp"):
                    yield layer, path


def violations(native):
    """'path: includes tsplinemm/<layer>/... (layer L may use ...)' for each offending include."""
    native = Path(native)
    out = []
    unknown_folders = sorted(
        p.name for root in (native / "include" / "tsplinemm", native / "src")
        if root.is_dir() for p in root.iterdir() if p.is_dir() and p.name not in ALLOWED)
    for name in unknown_folders:
        out.append(f"{name}/: a folder that is no layer (add it to scripts/check_layers.py)")
    for layer, path in layer_files(native):
        for used in INCLUDE.findall(path.read_text(errors="replace")):
            if used != layer and used not in ALLOWED[layer]:
                allowed = ", ".join(sorted(ALLOWED[layer])) or "no other layer"
                out.append(f"{path.relative_to(native)}: includes tsplinemm/{used}/ "
                           f"(layer {layer} may use {allowed})")
    return out


def main(argv):
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    found = violations(argv[1])
    for line in found:
        print(f"check_layers: {line}", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
