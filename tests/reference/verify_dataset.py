#!/usr/bin/env python3
"""Verify a `firmware-sim record` dataset with the real LeRobot 0.6.1 loader.

    /work/venvs/lerobot/bin/python tests/reference/verify_dataset.py <dataset_dir> \
        [--pusht-python /work/venvs/pusht/bin/python]

Checks (exit status 1 on any failure):
  1. `LeRobotDataset(repo_id, root=dir)` loads it (v3.0 metadata, tasks, episodes, stats, data);
     number of frames/episodes, fps and features equal meta/info.json.
  2. For sampled frames (first/last of every episode + random ones): each camera's image LeRobot
     returns (one camera, `observation.image`, or `record --wrist-camera`'s two,
     `observation.images.scene` and `observation.images.wrist`)
     (float32 CHW in [0, 1]) times 255 equals, byte for byte, the PNG stored in the parquet file
     (decoded independently with pyarrow + PIL), and `observation.state` / `action` / indices
     equal the stored values exactly.
  3. Diffusion-Policy style temporal queries work (delta_timestamps of LeRobot's Push-T config:
     2 observation frames, 16 actions) with padding masks at episode ends.
  4. meta/stats.json is loaded by LeRobot and the action min/max equal the data's.
     With `record --env-state`, `observation.environment_state` (16 float32) round-trips too,
     is queried with the observation frames, and its stats min/max equal the data's.
  5. (--pusht-python) frame 0 of every episode equals gym-pusht 0.1.8's own reset render for the
     recorded seed (meta/wrist_record.json), and the agent_pos equals observation.state (and,
     with `--env-state`, the environment_state of `obs_type="environment_state_agent_pos"`
     equals observation.environment_state); the
     recorded actions are also replayed open loop in gym-pusht and the number of leading
     byte-equal frames is reported (informative: long open-loop replays of the Chipmunk port are
     not bit-exact, see firmware-sim/README.md).
"""

import argparse
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("root", type=Path)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--pusht-python", default=None)
    a = ap.parse_args()

    import pyarrow.parquet as pq
    import torch
    from PIL import Image
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    fails = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            fails.append(what)

    info = json.loads((a.root / "meta/info.json").read_text())
    ds = LeRobotDataset("local/wrist-pusht", root=a.root)
    check(ds.meta.info.codebase_version == "v3.0", f"codebase_version {ds.meta.info.codebase_version}")
    check(len(ds) == info["total_frames"], f"len(ds) {len(ds)} == total_frames {info['total_frames']}")
    check(ds.num_episodes == info["total_episodes"], f"num_episodes {ds.num_episodes}")
    check(ds.fps == 10, f"fps {ds.fps}")
    cams = [k for k, f in info["features"].items() if f["dtype"] == "image"]
    check(cams in (["observation.image"], ["observation.images.scene", "observation.images.wrist"]),
          f"image features {cams}")
    check(ds.meta.camera_keys == cams and ds.meta.video_keys == [],
          f"camera keys {ds.meta.camera_keys}, video keys {ds.meta.video_keys}")

    # Independent decode of the stored columns.
    files = sorted((a.root / "data").glob("*/*.parquet"))
    table = pq.read_table(files[0]) if len(files) == 1 else None
    if table is None:
        import pyarrow as pa
        table = pa.concat_tables([pq.read_table(f) for f in files])
    imgs = {c: table.column(c).to_pylist() for c in cams}
    states = np.array(table.column("observation.state").to_pylist(), dtype=np.float32)
    actions = np.array(table.column("action").to_pylist(), dtype=np.float32)
    ENV = "observation.environment_state"
    has_env = ENV in info["features"]
    if has_env:
        check(info["features"][ENV]["dtype"] == "float32" and info["features"][ENV]["shape"] == [16],
              f"{ENV} feature {info['features'][ENV]}")
        envs = np.array(table.column(ENV).to_pylist(), dtype=np.float32)
    ep_col = np.array(table.column("episode_index").to_pylist())
    check(all(len(v) == len(ds) for v in imgs.values()), "parquet rows == len(ds)")

    rng = np.random.default_rng(0)
    idx = set(rng.integers(0, len(ds), size=a.samples).tolist())
    for e in range(ds.num_episodes):
        ep = ds.meta.episodes[e]
        idx.update([ep["dataset_from_index"], ep["dataset_to_index"] - 1])
    bad = 0
    for i in sorted(idx):
        item = ds[i]
        same = True
        for c in cams:
            img = item[c]
            ref = np.array(Image.open(io.BytesIO(imgs[c][i]["bytes"])).convert("RGB"))
            got = (img.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
            same &= tuple(img.shape) == (3, 96, 96) and img.dtype == torch.float32 and np.array_equal(got, ref)
        same = (same
                and np.array_equal(item["observation.state"].numpy(), states[i])
                and np.array_equal(item["action"].numpy(), actions[i])
                and (not has_env or np.array_equal(item[ENV].numpy(), envs[i]))
                and int(item["episode_index"]) == ep_col[i] and int(item["index"]) == i
                and item["task"] == "Push the T-shaped block onto the T-shaped target.")
        bad += not same
    check(bad == 0, f"{len(idx)} sampled frames: image/state/action/indices/task round-trip exactly ({bad} mismatches)")

    # Diffusion Policy's temporal queries (LeRobot's Push-T config: n_obs_steps 2, horizon 16).
    dt = {**{c: [-0.1, 0.0] for c in cams}, "observation.state": [-0.1, 0.0],
          "action": [i / 10 for i in range(-1, 15)]}
    if has_env:
        dt[ENV] = [-0.1, 0.0]
    dq = LeRobotDataset("local/wrist-pusht", root=a.root, delta_timestamps=dt)
    ep0 = dq.meta.episodes[0]
    last = ep0["dataset_to_index"] - 1
    it = dq[last]
    check(all(tuple(it[c].shape) == (2, 3, 96, 96) for c in cams) and tuple(it["action"].shape) == (16, 2),
          f"delta_timestamps shapes {[tuple(it[c].shape) for c in cams]} {tuple(it['action'].shape)}")
    check(bool(it["action_is_pad"][2:].all()) and not bool(it["action_is_pad"][:2].any()),
          "action padding past the episode end")
    loader = torch.utils.data.DataLoader(dq, batch_size=8, shuffle=True, num_workers=0)
    b = next(iter(loader))
    check(all(tuple(b[c].shape) == (8, 2, 3, 96, 96) for c in cams), "DataLoader batch")
    if has_env:
        check(tuple(it[ENV].shape) == (2, 16) and tuple(b[ENV].shape) == (8, 2, 16),
              f"{ENV} query shapes {tuple(it[ENV].shape)} {tuple(b[ENV].shape)}")

    st = ds.meta.stats
    check(np.allclose(st["action"]["min"], actions.min(0)) and np.allclose(st["action"]["max"], actions.max(0)),
          "stats action min/max")
    check(all(np.asarray(st[c]["mean"]).shape == (3, 1, 1) for c in cams), "image stats shape (3, 1, 1)")
    if has_env:
        check(np.allclose(st[ENV]["min"], envs.min(0)) and np.allclose(st[ENV]["max"], envs.max(0)),
              f"stats {ENV} min/max")

    if a.pusht_python:
        rec = json.loads((a.root / "meta/wrist_record.json").read_text())
        jobs = []
        for e in rec["episodes"]:
            ep = ds.meta.episodes[e["episode_index"]]
            lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
            jobs.append({"seed": e["seed"], "actions": actions[lo:hi].astype(float).tolist(), "from": lo})
        script = r'''
import json, sys, numpy as np, gymnasium as gym, gym_pusht  # noqa
jobs = json.load(sys.stdin)
env = gym.make("gym_pusht/PushT-v0", obs_type="pixels_agent_pos")
kenv = gym.make("gym_pusht/PushT-v0", obs_type="environment_state_agent_pos")
out = []
for j in jobs:
    kobs, _ = kenv.reset(seed=j["seed"])
    obs, _ = env.reset(seed=j["seed"])
    frames = [obs["pixels"]]; agent = [obs["agent_pos"].tolist()]; ok = False
    for t, a in enumerate(j["actions"]):
        obs, _, _, _, info = env.step(np.array(a, dtype=np.float64))
        ok |= bool(info["is_success"])
        if t + 1 < len(j["actions"]):
            frames.append(obs["pixels"]); agent.append(obs["agent_pos"].tolist())
    out.append({"frames": np.stack(frames).tobytes().hex(), "agent": agent, "success": ok,
                "env0": kobs["environment_state"].tolist()})
json.dump(out, sys.stdout)
'''
        r = subprocess.run([a.pusht_python, "-c", script], input=json.dumps(jobs), capture_output=True, text=True)
        if r.returncode != 0:
            check(False, "gym-pusht replay ran: " + r.stderr[-2000:])
        else:
            res = json.loads(r.stdout)
            first_ok, state_ok, env_ok, lead = 0, 0, 0, []
            for j, g in zip(jobs, res):
                n = len(j["actions"])
                gf = np.frombuffer(bytes.fromhex(g["frames"]), dtype=np.uint8).reshape(n, 96, 96, 3)
                ours = [np.array(Image.open(io.BytesIO(imgs[cams[0]][j["from"] + t]["bytes"])).convert("RGB"))
                        for t in range(n)]
                first_ok += np.array_equal(gf[0], ours[0])
                state_ok += np.array_equal(np.float32(g["agent"][0]), states[j["from"]])
                if has_env:
                    env_ok += np.array_equal(np.float32(g["env0"]), envs[j["from"]])
                k = 0
                while k < n and np.array_equal(gf[k], ours[k]):
                    k += 1
                lead.append(k)
            check(first_ok == len(jobs), f"frame 0 == gym-pusht reset render for {first_ok}/{len(jobs)} episodes")
            check(state_ok == len(jobs), f"observation.state at frame 0 == gym-pusht agent_pos for {state_ok}/{len(jobs)}")
            if has_env:
                check(env_ok == len(jobs),
                      f"{ENV} at frame 0 == gym-pusht environment_state for {env_ok}/{len(jobs)}")
            full = sum(l == len(j["actions"]) for l, j in zip(lead, jobs))
            print(f"info open-loop replay in gym-pusht: {full}/{len(jobs)} episodes byte-equal at every frame; "
                  f"leading equal frames median {int(np.median(lead))}, min {min(lead)}")
            print(f"info the recorded actions replayed open loop in gym-pusht reach success in "
                  f"{sum(g['success'] for g in res)}/{len(jobs)} episodes")

    print(f"{len(fails)} failed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
