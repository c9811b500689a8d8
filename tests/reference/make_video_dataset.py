#!/usr/bin/env python3
"""A LeRobot v3.0 dataset whose cameras are stored as video, written by LeRobot itself, and the
frames LeRobot decodes from it: the fixture of `wrist convert --calibrate <video dataset>`.

    /work/venvs/lerobot/bin/python tests/reference/make_video_dataset.py [out]
        (default tests/fixtures/video-dataset)

Writes `<out>/dataset/` with `LeRobotDataset.create(..., use_videos=True)` / `add_frame` /
`save_episode` (LeRobot 0.6.1's defaults: libsvtav1 AV1 in MP4, yuv420p, GOP 2, crf 30) and two
cameras, `observation.images.scene` (gym-pusht's 96x96 frames of the reference trajectories in
tests/fixtures/pusht/) and `observation.images.gripper` (the same frames mirrored left-right; the keys of the
two-cameras golden cases), plus
`observation.state` (agent_pos) and `action`. Episodes: traj_00 steps 0..EP0-1 and traj_01 steps
0..EP1-1 (LeRobot concatenates both into one MP4 per camera).

Then loads the dataset with `LeRobotDataset(root=...)` and writes `<out>/decoded.json`: for every
frame of the dataset in index order and each camera (scene, gripper), the sha256 and the mean of
the frame as LeRobot returns it (float32 CHW in [0, 1], times 255, rounded, back to HWC u8 bytes),
the states (float32 values), the decoder backend LeRobot used and the versions.
"""
import hashlib
import gzip
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

EP = [10, 8]
KEYS = ["observation.images.scene", "observation.images.gripper"]  # the two-camera golden cases' keys

root = Path(__file__).resolve().parents[2]
out = Path(sys.argv[1]) if len(sys.argv) > 1 else root / "tests" / "fixtures" / "video-dataset"
fx = root / "tests" / "fixtures" / "pusht"
ds_root = out / "dataset"
if ds_root.exists():
    shutil.rmtree(ds_root)
out.mkdir(parents=True, exist_ok=True)

import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset

features = {
    **{k: {"dtype": "video", "shape": (96, 96, 3), "names": ["height", "width", "channels"]} for k in KEYS},
    "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
    "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
}
ds = LeRobotDataset.create("local/wrist-video", fps=10, root=ds_root, features=features, use_videos=True,
                           robot_type="2d pointer")
frame = 96 * 96 * 3
for tj, n in zip(sorted(fx.glob("traj_*.json"))[: len(EP)], EP):
    j = json.loads(tj.read_text())
    obs = np.frombuffer(gzip.open(fx / f"{tj.stem}_obs96.u8.gz").read(), dtype=np.uint8).reshape(-1, 96, 96, 3)
    for t in range(n):
        img = obs[t]
        ds.add_frame({
            KEYS[0]: img,
            KEYS[1]: np.ascontiguousarray(img[:, ::-1]),
            "observation.state": np.array(j["steps"][t]["agent_pos"], dtype=np.float32),
            "action": np.array(j["actions"][t], dtype=np.float32),
            "task": "Push the T-shaped block onto the T-shaped target.",
        })
    ds.save_episode()
ds.finalize()

# what LeRobot's loader returns
back = LeRobotDataset("local/wrist-video", root=ds_root)
frames, states = [], []
for i in range(len(back)):
    it = back[i]
    row = []
    for k in KEYS:
        a = np.ascontiguousarray((it[k].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8))
        row.append({"sha256": hashlib.sha256(a.tobytes()).hexdigest(), "mean": float(a.mean())})
    frames.append(row)
    states.append([float(v) for v in it["observation.state"].numpy().astype(np.float32)])

from lerobot.datasets.video_utils import get_safe_default_video_backend

info = json.loads((ds_root / "meta" / "info.json").read_text())
meta = {
    "generator": "tests/reference/make_video_dataset.py",
    "lerobot": lerobot.__version__,
    "torch": torch.__version__,
    "decoder_backend": get_safe_default_video_backend(),
    "codec": info["features"][KEYS[0]]["info"]["video.codec"],
    "pix_fmt": info["features"][KEYS[0]]["info"]["video.pix_fmt"],
    "episodes": EP,
    "cameras": KEYS,
}
try:
    import av
    meta["pyav"] = av.__version__
except ImportError:
    pass
(out / "decoded.json").write_text(json.dumps({"meta": meta, "frames": frames, "states": states}, indent=1) + "\n")
old = out / "decoded.safetensors"
if old.exists():
    old.unlink()
print(f"wrote {ds_root} ({len(back)} frames, {back.num_episodes} episodes) and {out / 'decoded.json'}: {meta}")
