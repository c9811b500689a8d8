"""Blobs for the tests, made by the repository's `wrist` CLI (no torch, no LeRobot).

The CLI is found at $WRIST_BIN, else at target/release/wrist of the repository (built by
`cargo build --release -p wrist-convert`, or by the README's test command).
"""

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def wrist_bin() -> str:
    b = os.environ.get("WRIST_BIN") or str(REPO / "target" / "release" / "wrist")
    if not Path(b).exists():
        pytest.fail(f"the wrist CLI is missing at {b}: cargo build --release -p wrist-convert (or set WRIST_BIN)")
    return b


def run(*args) -> str:
    r = subprocess.run([wrist_bin(), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, f"wrist {' '.join(map(str, args))}: {r.stderr}"
    return r.stdout


def read_safetensors(path: Path) -> dict:
    """A safetensors file's F32 tensors as NumPy arrays (the format: u64 header length, JSON, data)."""
    b = path.read_bytes()
    (n,) = struct.unpack("<Q", b[:8])
    header = json.loads(b[8 : 8 + n])
    out = {}
    for k, v in header.items():
        if k == "__metadata__":
            continue
        assert v["dtype"] == "F32", (k, v["dtype"])
        s, e = v["data_offsets"]
        out[k] = np.frombuffer(b[8 + n + s : 8 + n + e], dtype="<f4").reshape(v["shape"])
    return out


@pytest.fixture(scope="session")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("wrist")


@pytest.fixture(scope="session")
def state_blob(work) -> Path:
    """The trained environment-state Push-T policy (models/pusht-state), f32."""
    out = work / "state.blob"
    run("convert", REPO / "models" / "pusht-state", "-o", out)
    return out


@pytest.fixture(scope="session")
def image_blob(work) -> Path:
    """A small untrained image policy (one 96x96 camera, down_dims 8,16, DDIM 4)."""
    ck = work / "image-ckpt"
    run("synth", "-o", ck, "--down-dims", "8,16", "--seed", "3")
    out = work / "image.blob"
    run("convert", ck, "-o", out, "--ddim-steps", "4")
    return out


@pytest.fixture(scope="session")
def keys(work) -> dict:
    """Two key pairs: `trusted` and `other`."""
    out = {}
    for name in ("trusted", "other"):
        run("keygen", "-o", work / name)
        out[name] = (work / f"{name}.key", work / f"{name}.pub")
    return out


@pytest.fixture(scope="session")
def signed_blob(work, state_blob, keys) -> Path:
    """The trained blob signed by `trusted`, counter 5, policy id `pusht-state`."""
    out = work / "signed.blob"
    run("sign", state_blob, "--key", keys["trusted"][0], "--counter", 5, "--policy-id", "pusht-state", "-o", out)
    return out


@pytest.fixture(scope="session")
def golden() -> dict:
    """LeRobot 0.7.1's closed loop of the trained policy (tests/fixtures/trained/pusht-state)."""
    return read_safetensors(REPO / "tests" / "fixtures" / "trained" / "pusht-state" / "io.safetensors")
