#!/usr/bin/env python3
"""Turn a generated model.safetensors into the model.skeleton that the policy fixtures ship.

Byte-for-byte the same as ``wgen strip`` (shared tools, ``wgen/src/main.rs``):

    skeleton = the first 8 + header_len bytes of model.safetensors, verbatim (length prefix and
               JSON header, padding included), followed by the raw data bytes of every tensor whose
               name ends with ``pos_grid`` or ``num_batches_tracked``, in the order the tensors
               appear in the header (which, for files written by the safetensors library, is also
               data_offsets order; this script checks that).

Every other tensor is made by the deterministic weight generator documented in
``make_policy_golden.py``; ``wgen build <skeleton> <seed> <out>`` (or the project's own Rust
implementation) rebuilds the file byte-identically from the skeleton and the case seed.

It also writes ``model.safetensors.sha256`` beside the skeleton, in the format of the shared cases
(``sha256sum`` output: ``<64 hex digits>  model.safetensors`` and a newline).

usage: strip_skeleton.py MODEL.safetensors [OUT_DIR]
       (OUT_DIR defaults to the folder of MODEL.safetensors; writes OUT_DIR/model.skeleton and
       OUT_DIR/model.safetensors.sha256)

Pure Python, standard library only.
"""
from __future__ import annotations

import hashlib
import json
import struct
import sys
from pathlib import Path


def kept(name: str) -> bool:
    """Tensors the generator does not make (LeRobot's own buffer values live in the skeleton)."""
    return name.endswith("pos_grid") or name.endswith("num_batches_tracked")


def header_entries(header_text: str) -> list[tuple[str, int, int]]:
    """(name, start, end) for every tensor, in header text order (as wgen reads it)."""
    hdr = json.loads(header_text)  # dicts keep the text order of their keys
    out = []
    for name, info in hdr.items():
        if name == "__metadata__":
            continue
        a, b = (int(x) for x in info["data_offsets"])
        out.append((name, a, b))
    return out


def strip(model: bytes) -> bytes:
    if len(model) < 8:
        raise ValueError("not a safetensors file (too short)")
    (hl,) = struct.unpack("<Q", model[:8])
    if 8 + hl > len(model):
        raise ValueError("header length beyond end of file")
    entries = header_entries(model[8:8 + hl].decode("utf-8"))
    # files written by the safetensors library: header order == data order, data contiguous
    pos = 0
    for name, a, b in entries:
        if a != pos or b < a:
            raise ValueError(f"{name}: data_offsets {a},{b} not contiguous in header order (expected start {pos})")
        pos = b
    if 8 + hl + pos != len(model):
        raise ValueError(f"file has {len(model)} bytes, header describes {8 + hl + pos}")
    parts = [model[:8 + hl]]
    for name, a, b in entries:
        if kept(name):
            parts.append(model[8 + hl + a:8 + hl + b])
    return b"".join(parts)


def main(argv: list[str]) -> int:
    if len(argv) not in (1, 2):
        print("usage: strip_skeleton.py MODEL.safetensors [OUT_DIR]", file=sys.stderr)
        return 2
    src = Path(argv[0])
    out_dir = Path(argv[1]) if len(argv) == 2 else src.parent
    model = src.read_bytes()
    skel = strip(model)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "model.skeleton").write_bytes(skel)
    digest = hashlib.sha256(model).hexdigest()
    (out_dir / "model.safetensors.sha256").write_text(f"{digest}  model.safetensors\n")
    print(f"{src}: {len(model)} bytes -> {out_dir / 'model.skeleton'} ({len(skel)} bytes), sha256 {digest}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
