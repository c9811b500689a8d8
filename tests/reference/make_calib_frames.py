#!/usr/bin/env python3
"""Calibration frames for `wrist convert --weights i8 --calibrate`: gym-pusht 0.1.8 observations.

Takes the 96x96 observations and agent positions of the reference trajectories in
tests/fixtures/pusht/ (traj_NN.json + traj_NN_obs96.u8.gz, made by gym-pusht itself, see
../shared/golden/README.md), every STRIDE-th step of each, and writes them as a safetensors file
with `obs.image` U8 [S, 96, 96, 3], `obs.state` F32 [S, 2] (raw agent position, as
gym-pusht's `agent_pos`) and `obs.env_state` F32 [S, 16] (gym-pusht's `environment_state`: the
8 block keypoints, `v.rotated(angle) + position` of the bar (-60,0),(60,0),(60,30),(-60,30) and
stem (-15,30),(15,30),(15,120),(-15,120) vertices, from the trajectory's block pose). These episodes are not the ones the policy golden cases were rolled out
on (those come from the scripted mover with the cases' own env seeds), so a test that calibrates
on this file and measures on a golden case does not see its test frames.

Standard library only.  usage: make_calib_frames.py [out] (default
tests/fixtures/calib/pusht-traj64.safetensors)
"""
import gzip, json, math, struct, sys
from pathlib import Path

# gym-pusht's block polygons (pusht_env.add_tee: length 4, scale 30), in keypoint order
BLOCK = [(-60, 0), (60, 0), (60, 30), (-60, 30), (-15, 30), (15, 30), (15, 120), (-15, 120)]


def keypoints(pos, angle):
    # pymunk Vec2d.rotated(angle) + position, in float64 as gym-pusht computes it
    c, s = math.cos(angle), math.sin(angle)
    out = []
    for x, y in BLOCK:
        out += [x * c - y * s + pos[0], x * s + y * c + pos[1]]
    return out

STRIDE = 25
PER_TRAJ = 8

root = Path(__file__).resolve().parents[2]
fx = root / "tests" / "fixtures" / "pusht"
out = Path(sys.argv[1]) if len(sys.argv) > 1 else root / "tests" / "fixtures" / "calib" / "pusht-traj64.safetensors"
frame = 96 * 96 * 3
images, states, envs, used = bytearray(), [], [], []
for tj in sorted(fx.glob("traj_*.json")):
    j = json.loads(tj.read_text())
    obs = gzip.open(fx / f"{tj.stem}_obs96.u8.gz").read()
    n = len(obs) // frame
    assert n == len(j["steps"]), (tj, n, len(j["steps"]))
    for t in range(0, STRIDE * PER_TRAJ, STRIDE):
        images += obs[t * frame:(t + 1) * frame]
        states += [float(v) for v in j["steps"][t]["agent_pos"]]
        envs += keypoints(j["steps"][t]["block_pos"], j["steps"][t]["block_angle"])
        used.append(f"{tj.stem}:{t}")
s = len(used)
img = bytes(images)
st = struct.pack(f"<{len(states)}f", *states)
ev = struct.pack(f"<{len(envs)}f", *envs)
header = {
    "__metadata__": {
        "source": "gym-pusht 0.1.8 reference trajectories (tests/fixtures/pusht/traj_*), every "
                  f"{STRIDE}th step, {PER_TRAJ} per trajectory",
        "frames": ",".join(used),
    },
    "obs.image": {"dtype": "U8", "shape": [s, 96, 96, 3], "data_offsets": [0, len(img)]},
    "obs.state": {"dtype": "F32", "shape": [s, 2], "data_offsets": [len(img), len(img) + len(st)]},
    "obs.env_state": {"dtype": "F32", "shape": [s, 16],
                      "data_offsets": [len(img) + len(st), len(img) + len(st) + len(ev)]},
}
h = json.dumps(header, separators=(",", ":")).encode()
h += b" " * (-len(h) % 8)
out.parent.mkdir(parents=True, exist_ok=True)
out.write_bytes(struct.pack("<Q", len(h)) + h + img + st + ev)
print(f"wrote {out} ({s} frames)")
