#!/usr/bin/env python
"""wrist inside LeRobot: the PyTorch checkpoint and its wrist blob (through lerobot_policy_wrist)
side by side on gym-pusht, with LeRobot's noise replayed into wrist.

For each held-out seed, two environments start from the same reset; each chunk's initial noise
is one draw of numpy.random.default_rng(seed) (float32, (1, horizon, action_dim)), given to
LeRobot's DiffusionModel.conditional_sample (its `noise` argument) and to the wrist policy's
select_action (its `noise` argument) for the same chunk index (both compute a chunk every
n_action_steps calls). Reports:
  - first-chunk actions: max |wrist - PyTorch| (px) over every episode's first n_action_steps;
  - per episode, the first step at which the two trajectories (agent position and the block's
    16 keypoints, px) differ by more than 1 px (or never, within the episode);
  - per-call latency of select_action through Python, both policies, same process, same core;
  - whether LeRobot's policy server runner accepts the plugin, and LeRobot's own diffusion.

usage: plugin_equivalence.py --torch-policy models/pusht-state --wrist-policy DIR
                             [--episodes 200] [--seed 100000] [--out results.json]
Run with LeRobot 0.7.1's interpreter, lerobot_policy_wrist and wrist installed
(tests/reference/pusht_state.sh plugin).
"""

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch


def load(path):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.pretrained_path = Path(path)
    cfg.device = "cpu"
    pol = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
    pol.eval()
    pre, post = make_pre_post_processors(
        cfg,
        pretrained_path=path,
        preprocessor_overrides={"device_processor": {"device": "cpu"}},
    )
    return pol, pre, post


def percentiles(xs):
    xs = np.asarray(xs) * 1e3
    return {
        "n": int(xs.size),
        "mean_ms": float(xs.mean()),
        "p50_ms": float(np.percentile(xs, 50)),
        "p99_ms": float(np.percentile(xs, 99)),
        "max_ms": float(xs.max()),
    }


def server_check(policy, pre, post):
    """Whether LeRobot's policy-server runner (PolicyRunner) takes this policy."""
    from lerobot.inference.policy_runner import PolicyRunner
    from lerobot.utils.feature_spec import FeatureSpec

    feats = tuple(
        FeatureSpec(name=k, shape=tuple(v.shape), dtype="float32", semantics="pusht")
        for k, v in policy.config.input_features.items()
    )
    action = FeatureSpec(name="action", shape=(2,), dtype="float32", semantics="pusht")
    try:
        PolicyRunner(policy, pre, post, action_interval=0.1, features=feats, action_feature=action)
        return "accepted"
    except Exception as e:  # noqa: BLE001 - the message is the finding
        return f"refused: {type(e).__name__}: {e}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--torch-policy", required=True)
    ap.add_argument("--wrist-policy", required=True)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=100000)
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--tol-px", type=float, default=1.0)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()

    import gymnasium as gym
    import gym_pusht  # noqa: F401
    import lerobot
    from lerobot.envs.utils import preprocess_observation
    from lerobot.utils.import_utils import register_third_party_plugins

    import wrist

    torch.set_num_threads(1)
    register_third_party_plugins()
    pt, pt_pre, pt_post = load(a.torch_policy)
    wr, wr_pre, wr_post = load(a.wrist_policy)
    assert wr.name == "wrist", wr.name
    horizon, adim, nact = pt.config.horizon, 2, pt.config.n_action_steps

    # LeRobot's noise, replayed: conditional_sample takes the episode's next draw
    replay = {}
    orig = pt.diffusion.conditional_sample

    def conditional_sample(batch_size, global_cond=None, generator=None, noise=None):
        return orig(batch_size, global_cond=global_cond, generator=generator, noise=replay["noise"])

    pt.diffusion.conditional_sample = conditional_sample

    def obs_batch(o):
        return preprocess_observation({k: np.asarray(v)[None] for k, v in o.items()})

    first_chunk_err = 0.0
    diverge = []
    episodes = []
    lat = {"torch_all": [], "torch_chunk": [], "wrist_all": [], "wrist_chunk": []}
    for ep in range(a.episodes):
        seed = a.seed + ep
        rng = np.random.default_rng(seed)
        envs = [gym.make("gym_pusht/PushT-v0", obs_type="environment_state_agent_pos") for _ in range(2)]
        obs = [e.reset(seed=seed)[0] for e in envs]
        pt.reset()
        wr.reset()
        first = None
        done = [False, False]
        success = [False, False]
        max_cov = [0.0, 0.0]
        for step in range(a.max_steps):
            chunk = step % nact == 0
            if chunk:
                noise = torch.from_numpy(rng.standard_normal((1, horizon, adim), dtype=np.float32))
                replay["noise"] = noise
            acts = []
            for i, (pol, pre, post) in enumerate(((pt, pt_pre, pt_post), (wr, wr_pre, wr_post))):
                x = pre(obs_batch(obs[i]))
                t0 = time.perf_counter()
                with torch.inference_mode():
                    act = pol.select_action(x) if i == 0 else pol.select_action(x, noise=noise if chunk else None)
                dt = time.perf_counter() - t0
                name = "torch" if i == 0 else "wrist"
                lat[f"{name}_all"].append(dt)
                if chunk:
                    lat[f"{name}_chunk"].append(dt)
                acts.append(post(act).numpy()[0])
            if step < nact:
                first_chunk_err = max(first_chunk_err, float(np.abs(acts[0] - acts[1]).max()))
            for i in range(2):
                if not done[i]:
                    obs[i], r, term, trunc, info = envs[i].step(acts[i])
                    max_cov[i] = max(max_cov[i], float(info.get("coverage", r)))
                    if term:
                        done[i] = True
                        success[i] = bool(info.get("is_success", term))
            if first is None:
                d = max(
                    float(np.abs(obs[0]["agent_pos"] - obs[1]["agent_pos"]).max()),
                    float(np.abs(obs[0]["environment_state"] - obs[1]["environment_state"]).max()),
                )
                if d > a.tol_px or done[0] != done[1]:
                    first = step + 1
            if all(done):
                break
        diverge.append(first)
        episodes.append(
            {"seed": seed, "first_diverge_step": first, "success": success, "max_coverage": max_cov}
        )
        if (ep + 1) % 20 == 0:
            print(f"{ep + 1} episodes: first-chunk max error {first_chunk_err:.2e} px", flush=True)

    never = sum(d is None for d in diverge)
    steps = np.array([d for d in diverge if d is not None])
    dist = {
        "never_within_episode": never,
        "diverged": int(steps.size),
        "quantiles_of_diverged": {
            q: int(np.percentile(steps, p)) for q, p in (("p10", 10), ("p50", 50), ("p90", 90))
        }
        if steps.size
        else None,
        "min": int(steps.min()) if steps.size else None,
        "histogram_edges": [1, 9, 17, 33, 65, 129, 301],
        "histogram": np.histogram(steps, bins=[1, 9, 17, 33, 65, 129, 301])[0].tolist() if steps.size else [],
    }
    s_pt = sum(e["success"][0] for e in episodes)
    s_wr = sum(e["success"][1] for e in episodes)
    result = {
        "what": "PyTorch (LeRobot 0.7.1) vs wrist through lerobot_policy_wrist, LeRobot's noise replayed",
        "torch_policy": a.torch_policy,
        "wrist_policy": a.wrist_policy,
        "episodes": a.episodes,
        "first_seed": a.seed,
        "first_chunk_max_abs_error_px": first_chunk_err,
        "divergence_tol_px": a.tol_px,
        "first_divergence_step": dist,
        "success_side_by_side": {"torch": s_pt, "wrist": s_wr},
        "latency_select_action": {k: percentiles(v) for k, v in lat.items()},
        "policy_server_runner": {"torch": server_check(pt, pt_pre, pt_post), "wrist": server_check(wr, wr_pre, wr_post)},
        "machine": {"cpu": platform.processor() or platform.machine(), "wrist_kernel_path": wrist.kernel_path()},
        "versions": {"lerobot": lerobot.__version__, "torch": torch.__version__, "wrist": wrist.__version__},
        "per_episode": episodes,
    }
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                result["machine"]["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    print(json.dumps({k: v for k, v in result.items() if k != "per_episode"}, indent=1))
    if a.out:
        a.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
