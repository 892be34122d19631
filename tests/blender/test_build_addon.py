"""The add-on zip written by build_addon.py (layout, model and notice; no Blender needed)."""
import ast
import re
import importlib.util
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ADDON = REPO / "addon" / "tsplinemm_blender"


def load_build_addon():
    spec = importlib.util.spec_from_file_location("build_addon", REPO / "build_addon.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_zip_layout(tmp_path):
    ba = load_build_addon()
    module = tmp_path / "_tsplinemm.cpython-311-x86_64-linux-gnu.so"
    module.write_bytes(b"\x7fELF fake")
    model = tmp_path / "m.tsmm"
    model.write_bytes(b"model bytes")
    before = sorted(p.relative_to(ADDON) for p in ADDON.rglob("*") if "__pycache__" not in p.parts)
    out = ba.write_zip(str(tmp_path / "dist" / "x.zip"), str(module), str(model), "ICT notice")
    names = zipfile.ZipFile(out).namelist()
    assert "tsplinemm_blender/__init__.py" in names
    assert "tsplinemm_blender/blender_manifest.toml" in names
    assert "tsplinemm_blender/native/_tsplinemm.cpython-311-x86_64-linux-gnu.so" in names
    assert "tsplinemm_blender/models/default.tsmm" in names
    assert "tsplinemm_blender/models/ICT-FaceKit-LICENSE.txt" in names
    assert "tsplinemm_blender/LICENSE" in names
    assert zipfile.ZipFile(out).read("tsplinemm_blender/LICENSE") == (REPO / "LICENSE").read_bytes()
    assert b"MIT License" in zipfile.ZipFile(out).read("tsplinemm_blender/LICENSE")
    assert zipfile.ZipFile(out).read("tsplinemm_blender/models/ICT-FaceKit-LICENSE.txt") == b"ICT notice"
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    assert zipfile.ZipFile(out).read("tsplinemm_blender/models/default.tsmm") == b"model bytes"
    # Nothing was written into the add-on folder.
    assert sorted(p.relative_to(ADDON) for p in ADDON.rglob("*") if "__pycache__" not in p.parts) == before
    assert not list(tmp_path.glob("dist/*.part"))


# Blender 4.2's extension manifest rules (schema 1.0.0, the strict checks `blender --command
# extension validate` applies), restated here because Debian's Blender 3.4 has no validator.
ADDON_TAGS = {"3D View", "Add Curve", "Add Mesh", "Animation", "Bake", "Camera", "Compositing", "Development",
              "Game Engine", "Geometry Nodes", "Grease Pencil", "Import-Export", "Lighting", "Material",
              "Modeling", "Mesh", "Node", "Object", "Paint", "Pipeline", "Physics", "Render", "Rigging", "Scene",
              "Sculpt", "Sequencer", "System", "Text Editor", "Tracking", "User Interface", "UV"}
ACCEPTED_LICENSES = {"SPDX:GPL-2.0-or-later", "SPDX:GPL-3.0-or-later", "SPDX:LGPL-2.1-or-later",
                     "SPDX:LGPL-3.0-or-later", "SPDX:BSD-1-Clause", "SPDX:BSD-2-Clause", "SPDX:BSD-3-Clause",
                     "SPDX:BSL-1.0", "SPDX:MIT", "SPDX:MIT-0", "SPDX:MPL-2.0", "SPDX:Pixar", "SPDX:Zlib"}
PLATFORMS = {"windows-x64", "windows-arm64", "macos-x64", "macos-arm64", "linux-x64"}
PERMISSIONS = {"files", "network", "clipboard", "camera", "microphone"}
SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(?:-[0-9A-Za-z.-]+)?(?:\+[0-9A-Za-z.-]+)?$")


def terse_problem(text):
    """Tagline and permission reasons: <= 64 characters, trimmed, no control characters, not
    ending in punctuation (closing brackets allowed)."""
    if not isinstance(text, str) or not text.strip():
        return "empty"
    if len(text) > 64:
        return f"{len(text)} > 64 characters"
    if text != text.strip() or re.search(r"[\x00-\x1f\x7f]", text):
        return "white space or control characters"
    if not (text[-1].isalnum() or text[-1] in ")]}"):
        return "ends with punctuation"
    return None


def manifest_problems(m):
    problems = []
    required = {"schema_version": str, "id": str, "version": str, "name": str, "tagline": str, "maintainer": str,
                "type": str, "blender_version_min": str, "license": list}
    optional = {"blender_version_max": str, "website": str, "copyright": list, "permissions": dict, "tags": list,
                "platforms": list, "wheels": list, "build": dict}
    for key, kind in required.items():
        if key not in m:
            problems.append(f"missing {key}")
        elif not isinstance(m[key], kind):
            problems.append(f"{key} must be a {kind.__name__}")
    for key, kind in optional.items():
        if key in m and not isinstance(m[key], kind):
            problems.append(f"{key} must be a {kind.__name__}")
    if problems:
        return problems
    unknown = set(m) - set(required) - set(optional)
    if unknown:
        problems.append(f"unknown keys {sorted(unknown)}")
    pid = m["id"]
    if not pid.isidentifier() or "__" in pid or pid.startswith("_") or pid.endswith("_"):
        problems.append("id must be a Python identifier without leading/trailing/double underscores")
    for key in ("schema_version", "version"):
        if not SEMVER.match(m[key]):
            problems.append(f"{key} is not a semantic version")
    for key in ("name", "maintainer"):
        if m[key] != m[key].strip() or not m[key]:
            problems.append(f"{key} must be a trimmed non-empty string")
    if (p := terse_problem(m["tagline"])) is not None:
        problems.append(f"tagline: {p}")
    if m["type"] not in {"add-on", "theme"}:
        problems.append("type must be add-on or theme")
    for key in ("blender_version_min", "blender_version_max"):
        if key in m and m[key] and not re.fullmatch(r"\d+\.\d+\.\d+", m[key]):
            problems.append(f"{key} must be X.Y.Z")
    if not m["license"] or any(lic not in ACCEPTED_LICENSES for lic in m["license"]):
        problems.append(f"license {m['license']} is not among the accepted SPDX identifiers")
    for text in m.get("copyright", []):
        year, _, holder = text.partition(" ")
        if not (year.isdigit() or (year.count("-") == 1 and all(y.isdigit() for y in year.split("-")))):
            problems.append(f"copyright {text!r} must start with a year or a year range")
        if not holder.strip():
            problems.append(f"copyright {text!r} has no holder")
    for key, reason in m.get("permissions", {}).items():
        if key not in PERMISSIONS:
            problems.append(f"unknown permission {key}")
        elif (p := terse_problem(reason)) is not None:
            problems.append(f"permission {key}: {p}")
    if m["type"] == "add-on" and any(t not in ADDON_TAGS for t in m.get("tags", [])):
        problems.append(f"tags {m['tags']} not all in the add-on tag list")
    if any(p not in PLATFORMS for p in m.get("platforms", [])):
        problems.append("unknown platform")
    for key in ("paths", "paths_exclude_pattern"):
        if key in m.get("build", {}) and not all(isinstance(x, str) and x for x in m["build"][key]):
            problems.append(f"build.{key} must be non-empty strings")
    return problems


def test_versions_agree_and_manifest_is_valid():
    ba = load_build_addon()
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text())
    assert manifest_problems(manifest) == []
    assert manifest["id"] == "tsplinemm_blender" and manifest["type"] == "add-on"
    assert manifest["version"] == ba.addon_version()
    assert manifest["blender_version_min"] >= "4.2.0"
    # The licence agrees with the repository's LICENSE file.
    assert manifest["license"] == ["SPDX:MIT"]
    assert (REPO / "LICENSE").read_text().startswith("MIT License")
    # The zip holds the add-on in one top folder, which 4.2's Install from Disk accepts.
    assert manifest["platforms"] == ["linux-x64"]  # it ships a compiled module


@pytest.mark.parametrize("field, value, message", [
    ("tagline", "A tagline that ends with a full stop.", "punctuation"),
    ("tagline", "x" * 65, "65 > 64"),
    ("license", ["SPDX:CC-BY-NC-4.0"], "accepted SPDX"),
    ("license", ["MIT"], "accepted SPDX"),
    ("id", "tsplinemm__blender", "identifier"),
    ("version", "0.1", "semantic"),
    ("blender_version_min", "4.2", "X.Y.Z"),
    ("tags", ["Faces"], "tag list"),
    ("copyright", ["tsplinemm developers"], "year"),
    ("permissions", {"files": "Read files."}, "punctuation"),
    ("permissions", {"disk": "Read files"}, "unknown permission"),
])
def test_manifest_checks_catch_bad_values(field, value, message):
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text())
    manifest[field] = value
    assert any(message in p for p in manifest_problems(manifest)), manifest_problems(manifest)


def test_manifest_without_required_field_is_invalid():
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text())
    del manifest["maintainer"]
    assert manifest_problems(manifest) == ["missing maintainer"]


def test_addon_uses_relative_imports_only():
    for path in ADDON.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                assert not node.module.startswith("tsplinemm_blender"), f"{path.name}: absolute import of the add-on"
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("tsplinemm_blender") for a in node.names), path.name


def test_incomplete_module_is_refused(tmp_path):
    ba = load_build_addon()
    partial = tmp_path / "_tsplinemm.cpython-311-x86_64-linux-gnu.so"
    partial.write_bytes(b"")
    with pytest.raises(SystemExit, match="incomplete"):
        ba.check_module(str(partial))
