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

    dtypes = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}

    def read(view_index, byte_offset, dtype, count):
        view = doc["bufferViews"][view_index]
        return np.frombuffer(blob, dtype, count, view.get("byteOffset", 0) + byte_offset)

    def array(index):
        """An accessor's values, a sparse one's (glTF 2.0 Sec. 3.6.2.3) written over its base."""
        a = doc["accessors"][index]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[a["type"]]
        dtype = dtypes[a["componentType"]]
        if "bufferView" in a:
            out = read(a["bufferView"], a.get("byteOffset", 0), dtype, a["count"] * width).reshape(a["count"], width)
        else:
            out = np.zeros((a["count"], width), dtype)
        if "sparse" in a:
            sparse = a["sparse"]
            idx, val = sparse["indices"], sparse["values"]
            rows = read(idx["bufferView"], idx.get("byteOffset", 0), dtypes[idx["componentType"]], sparse["count"])
            assert np.all(np.diff(rows.astype(np.int64)) > 0)  # strictly increasing, as glTF asks
            out = out.copy()
            out[rows] = read(val["bufferView"], val.get("byteOffset", 0), dtype, sparse["count"] * width).reshape(-1, width)
        return out

    return doc, array
