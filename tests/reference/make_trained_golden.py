#!/usr/bin/env python3
"""Golden reference data for a TRAINED checkpoint (LeRobot 0.7.1, CPU float32).

tests/fixtures/trained/pusht-state/: LeRobot's outputs for the committed environment-state Push-T
policy (models/pusht-state/, trained by tests/reference/pusht_state.sh), so that fidelity and the
quantisation error are tested on trained weights and not only on generator weights.

What it does
============
1. Loads the checkpoint as a user would: ``DiffusionPolicy.from_pretrained(dir)`` and
   ``make_pre_post_processors(policy.config, pretrained_path=dir)`` (the saved normaliser and
   unnormaliser statistics); the sampler is the saved config's (DDIM, num_inference_steps).
2. A closed loop in gym-pusht 0.1.8 (``gym.make("gym_pusht/PushT-v0",
   obs_type="environment_state_agent_pos")``, ``reset(seed=ENV_SEED)``): STEPS control steps of
   ``select_action`` with the initial noise of every chunk fixed,
   ``numpy.random.default_rng(SEED).standard_normal((K, horizon, action_dim), float32)``, each
   action stepped in the environment; the observations (agent position, block keypoints, both
   rounded to float32 as ``preprocess_observation`` does) are kept. The states therefore come
   from the trained policy's own trajectory (on its data distribution), not from a scripted mover.
3. The same observations and noise are replayed by ``make_policy_golden.rollout`` (a fresh
   ``reset()``), which captures the denoised chunks and the global conditioning; the replay's
   actions must equal the closed loop's bit for bit (checked).

Files: ``io.safetensors`` in the golden case format (``obs.state`` [S, 2], ``obs.env_state`` [S, 16],
``noise`` [K, horizon, 2], ``expected.action`` [S, 2], ``expected.chunk`` [K, horizon, 2],
``expected.features`` [K, n_obs, 0], ``expected.global_cond`` [K, n_obs * 18]; metadata
ddim_steps, n_obs_steps, horizon, n_action_steps, steps, chunks) and ``meta.json`` (versions,
command, seeds, the sha256 of the checkpoint's files, the closed loop's coverage). The weights are
not copied: the case names ``models/pusht-state`` and its model.safetensors sha256.

usage: python make_trained_golden.py --checkpoint models/pusht-state --out tests/fixtures/trained/pusht-state
"""
import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_policy_golden as g  # noqa: E402

SEED = 35
ENV_SEED = 424242
STEPS = 64


def sha256(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def main() -> None:
    a = argparse.ArgumentParser()
    a.add_argument("--checkpoint", required=True)
    a.add_argument("--out", required=True)
    a.add_argument("--seed", type=int, default=SEED)
    a.add_argument("--env-seed", type=int, default=ENV_SEED)
    a.add_argument("--steps", type=int, default=STEPS)
    args = a.parse_args()

    import gymnasium as gym
    import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    g.set_deterministic()
    ck = Path(args.checkpoint)
    policy = DiffusionPolicy.from_pretrained(str(ck))
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ck))
    cfg = policy.config
    S = args.steps
    K = g.n_chunks(S, cfg.n_action_steps)
    A = cfg.action_feature.shape[0]
    noise = np.random.default_rng(args.seed).standard_normal((K, cfg.horizon, A), dtype=np.float32)

    # closed loop
    env = gym.make("gym_pusht/PushT-v0", obs_type="environment_state_agent_pos")
    obs, _ = env.reset(seed=args.env_seed)
    states, env_states, actions, coverage = [], [], [], []
    policy.reset()
    k = 0
    for s in range(S):
        raw = {"agent_pos": obs["agent_pos"][None], "environment_state": obs["environment_state"][None]}
        st = preprocess_observation(raw)
        states.append(st["observation.state"][0].numpy().astype(np.float32))
        env_states.append(st["observation.environment_state"][0].numpy().astype(np.float32))
        due = len(policy._queues["action"]) == 0
        nz = torch.from_numpy(np.ascontiguousarray(noise[k][None])) if due else None
        k += int(due)
        with torch.inference_mode():
            act = post(policy.select_action(pre(st), noise=nz))
        act = act.detach().cpu().numpy().reshape(-1)
        actions.append(act.astype(np.float32))
        obs, _, terminated, _, info = env.step(act.astype(np.float64))
        coverage.append(float(info.get("coverage", float("nan"))))
        if terminated:
            raise SystemExit(f"the episode ended at step {s + 1} of {S}: choose another --env-seed")
    states, env_states = np.stack(states), np.stack(env_states)

    # replay with captures
    res, chunk_steps, queued = g.rollout(policy, pre, post, None, states, noise, env_states)
    assert len(chunk_steps) == K, (chunk_steps, K)
    assert np.array_equal(res["expected.action"].numpy(), np.stack(actions)), "replay differs from the closed loop"
    notes = g.consistency_checks(policy, post, res, chunk_steps, queued)
    notes.append("the replay's actions equal the closed loop's bit for bit")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tensors = {
        "obs.state": np.ascontiguousarray(states),
        "obs.env_state": np.ascontiguousarray(env_states),
        "noise": noise,
        **{k: v.numpy() for k, v in res.items()},
    }
    md = {"ddim_steps": str(cfg.num_inference_steps), "n_obs_steps": str(cfg.n_obs_steps),
          "horizon": str(cfg.horizon), "n_action_steps": str(cfg.n_action_steps),
          "steps": str(S), "chunks": str(K)}
    g.write_safetensors(out / "io.safetensors", tensors, md)
    (out / "io.safetensors").chmod(0o644)
    try:
        rel = os.path.relpath(ck.resolve(), Path(__file__).resolve().parents[2])
    except ValueError:
        rel = str(ck)
    meta = {
        "case": "pusht-state (trained)",
        "generator": "tests/reference/make_trained_golden.py",
        "command": "make_trained_golden.py " + " ".join("<path>" if os.path.isabs(x) else x for x in sys.argv[1:]),
        "versions": g.versions(),
        "checkpoint": rel,
        "checkpoint_sha256": {p.name: sha256(p) for p in sorted(ck.iterdir()) if p.is_file()},
        "seed": args.seed,
        "env_seed": args.env_seed,
        "steps": S,
        "chunks": K,
        "chunk_env_steps": chunk_steps,
        "ddim_steps": cfg.num_inference_steps,
        "noise": f"numpy.random.default_rng({args.seed}).standard_normal(({K}, {cfg.horizon}, {A}), dtype=np.float32)",
        "environment": "gym_pusht/PushT-v0, obs_type environment_state_agent_pos, closed loop on LeRobot's actions",
        "coverage": {"final": coverage[-1], "max": max(coverage)},
        "checks": notes,
        "io_shapes": {k: list(v.shape) for k, v in tensors.items()},
        "threads": 1,
        "device": "cpu",
        "dtype": "float32",
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {out}: {S} steps, {K} chunks, final coverage {coverage[-1]:.3f}, max {max(coverage):.3f}")
    for n in notes:
        print("  " + n)


if __name__ == "__main__":
    main()
