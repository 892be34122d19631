"""glTF checks shared by the CLI's and the add-on's tests: the Khronos glTF Validator (npm package
gltf-validator, run with node; scripts/setup.sh installs it into tools/node/) and a plain .glb
reader."""
import json
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
VALIDATOR = REPO / "tools" / "node" / "node_modules" / "gltf-validator"
VALIDATE_JS = """
const validator = require(process.argv[1]);
const bytes = new Uint8Array(require('fs').readFileSync(process.argv[2]));
validator.validateBytes(bytes).then(r => console.log(JSON.stringify(r.issues)),
                                    e => { console.error(String(e)); process.exit(1); });
"""


def validate_glb(path):
    """The Khronos glTF Validator's issues of a .glb (scripts/setup.sh installs it)."""
    if shutil.which("node") is None or not VALIDATOR.exists():
        pytest.skip("the glTF Validator is not installed (bash scripts/setup.sh installs it)")
    run = subprocess.run(["node", "-e", VALIDATE_JS, str(VALIDATOR), str(path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def read_glb(path):
    """(JSON, binary chunk) of a .glb, and a reader of accessor arrays."""
    data = Path(path).read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    size, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    doc = json.loads(data[20:20 + size])
    bin_size, bin_kind = struct.unpack_from("<I4s", data, 20 + size)
    assert bin_kind == b"BIN\0"
    blob = data[28 + size:28 + size + bin_size]

    def array(index):
        a = doc["accessors"][index]
        view = doc["bufferViews"][a["bufferView"]]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[a["type"]]
        dtype = {5126: np.float32, 5125: np.uint32}[a["componentType"]]
        start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        return np.frombuffer(blob, dtype, a["count"] * width, start).reshape(a["count"], width)

    return doc, array
