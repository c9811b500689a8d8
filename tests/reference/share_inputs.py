#!/usr/bin/env python3
"""Keeps one copy of a case's camera frames when two fixture cases hold the same ones.

    python3 share_inputs.py <case dir> <fixture root> <other case>

A case that another LeRobot release made from the same seeds (``tests/fixtures/policy-0.7.1/<c>``
beside ``tests/fixtures/policy/<c>``) has the very same ``obs.image`` tensor: the frames are
rendered by gym-pusht before LeRobot runs. This script checks that the two tensors are equal byte
for byte, rewrites ``<case dir>/io.safetensors`` without ``obs.image`` (every other tensor and the
metadata as they were) and writes ``<case dir>/inputs.json``::

    {"io.safetensors sha256": <the full file's sha256, as meta.json lists it>,
     "tensors": {"obs.image": {"from": "<other case>/io.safetensors",   (relative to the root)
                               "dtype": "U8", "shape": [...], "sha256": <of the tensor's bytes>}}}

The tests (``wrist_tests::materialize_from``) put the tensor back from the other case, after
checking its sha256, and so rebuild the full io.safetensors; its sha256 equals the recorded one
(checked too). The writer is the golden generator's deterministic layout (tensors by dtype size
descending, then name; compact JSON header, ``__metadata__`` first, padded to 8 bytes).
Standard library only.
"""

import hashlib
import json
import struct
import sys
from pathlib import Path

SIZES = {"F32": 4, "U8": 1}


def read(path: Path):
    b = path.read_bytes()
    n = struct.unpack("<Q", b[:8])[0]
    header = json.loads(b[8:8 + n])
    meta = header.pop("__metadata__", {})
    data = b[8 + n:]
    tensors = {k: (v["dtype"], v["shape"], data[v["data_offsets"][0]:v["data_offsets"][1]])
               for k, v in header.items()}
    return meta, tensors, b


def write(path: Path, meta: dict, tensors: dict) -> None:
    order = sorted(tensors, key=lambda k: (-SIZES[tensors[k][0]], k))
    header = {"__metadata__": {k: meta[k] for k in sorted(meta)}}
    off, blobs = 0, []
    for k in order:
        dt, shape, raw = tensors[k]
        header[k] = {"dtype": dt, "shape": shape, "data_offsets": [off, off + len(raw)]}
        blobs.append(raw)
        off += len(raw)
    h = json.dumps(header, separators=(",", ":")).encode("utf-8")
    h += b" " * (-len(h) % 8)
    path.write_bytes(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def main() -> int:
    case, root, other = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
    io = case / "io.safetensors"
    meta, tensors, full = read(io)
    _, theirs, _ = read(root / other / "io.safetensors")
    # the rebuilt file must be this one: check the writer reproduces it before changing anything
    probe = case / "io.safetensors.probe"
    write(probe, meta, tensors)
    same = probe.read_bytes() == full
    probe.unlink()
    if not same:
        print(f"{io}: not in the generator's layout; left as it is", file=sys.stderr)
        return 1
    shared = {}
    for k in ("obs.image",):
        if k not in tensors:
            continue
        if k not in theirs or theirs[k] != tensors[k]:
            print(f"{io}: {k} differs from {other}'s; left as it is", file=sys.stderr)
            return 1
        dt, shape, raw = tensors.pop(k)
        shared[k] = {"from": f"{other}/io.safetensors", "dtype": dt, "shape": shape,
                     "sha256": hashlib.sha256(raw).hexdigest()}
    if not shared:
        return 0
    write(io, meta, tensors)
    (case / "inputs.json").write_text(json.dumps(
        {"io.safetensors sha256": hashlib.sha256(full).hexdigest(), "tensors": shared}, indent=1) + "\n")
    print(f"{io}: {', '.join(shared)} shared with {other} ({len(full)} -> {io.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
