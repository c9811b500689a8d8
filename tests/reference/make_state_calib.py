"""Calibration states for the trained environment-state policy's i8 blob.

tests/fixtures/calib/pusht-state-demo128.safetensors: 128 frames of the training demonstrations
(`firmware-sim record --env-state --demo`, the dataset of tests/reference/pusht_state.sh): 8 runs
of 16 consecutive frames (in index order), the runs' starts evenly spaced over the dataset
(round(i * (N - 16) / 7) for i = 0..7); `obs.state` F32 [128, 2] (agent position) and
`obs.env_state` F32 [128, 16] (the block keypoints), what `wrist convert --calibrate` reads for a
policy without a camera. The calibration rollout reads the frames as one trajectory, 8 actions
per chunk: 16 chunks of 10 DDIM steps, whose observation windows are the policy's own (but for
each run's first). Needs pyarrow, numpy and
safetensors (the LeRobot interpreter has them).

usage: python make_state_calib.py <dataset dir> <out.safetensors>
"""
import glob
import os
import sys

import numpy as np
import pyarrow.parquet as pq
from safetensors.numpy import save_file

SEGMENTS = int(os.environ.get("SEGMENTS", 8))
SEGMENT = int(os.environ.get("SEGMENT", 16))


def main(root: str, out: str) -> None:
    files = sorted(glob.glob(os.path.join(root, "data", "chunk-*", "file-*.parquet")))
    if not files:
        raise SystemExit(f"{root}: no data/chunk-*/file-*.parquet (not a LeRobot v3.0 dataset)")
    tables = [pq.read_table(f, columns=["index", "observation.state", "observation.environment_state"]) for f in files]
    idx = np.concatenate([tb.column("index").to_numpy() for tb in tables])
    state = np.concatenate([np.stack(tb.column("observation.state").to_numpy(zero_copy_only=False)) for tb in tables])
    env = np.concatenate(
        [np.stack(tb.column("observation.environment_state").to_numpy(zero_copy_only=False)) for tb in tables]
    )
    order = np.argsort(idx, kind="stable")
    state, env = state[order].astype(np.float32), env[order].astype(np.float32)
    n = len(order)
    # SEGMENTS runs of SEGMENT consecutive frames, their starts evenly spaced over the dataset:
    # the calibration rollout reads the frames as one trajectory, so consecutive frames give the
    # observation windows the policy sees (only a run's first window pairs unrelated frames)
    starts = [round(i * (n - SEGMENT) / (SEGMENTS - 1)) for i in range(SEGMENTS)]
    pick = [s + j for s in starts for j in range(SEGMENT)]
    save_file({"obs.state": np.ascontiguousarray(state[pick]), "obs.env_state": np.ascontiguousarray(env[pick])}, out)
    print(f"wrote {out}: {len(pick)} of {n} frames, state {state.shape[1]}, environment state {env.shape[1]}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2])
