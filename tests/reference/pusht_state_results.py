"""Results of the trained environment-state Push-T policy (tests/reference/pusht_state.sh).

`--work W --out results.json`: reads the closed-loop evaluations under W/eval/ (wrist's device
loop reports wrist-{f32,f16,i8}.json from `firmware-sim --report`, and LeRobot's
lerobot/eval_info.json and its recordings from `lerobot-eval`), and writes per evaluation the
success count with its Wilson 95 % interval, mean final and max coverage, mean max reward
(gym-pusht's reward: clip(coverage / 0.95, 0, 1)), and for each wrist blob the two-proportion
z-test (pooled, two-sided) against LeRobot and against wrist f32; also wrist's per-call latency,
deadline misses and heap allocations. Prints a Markdown table.

`--loss train.log --out loss.png`: the training loss curve from lerobot-train's log lines
(`step:N ... loss:X`), which needs matplotlib.
"""
import argparse
import glob
import json
import math
import os
import re

Z95 = 1.959963984540054


def wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + Z95 * Z95 / n
    c = (p + Z95 * Z95 / (2 * n)) / d
    h = Z95 * math.sqrt(p * (1 - p) / n + Z95 * Z95 / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def two_proportion(k1: int, n1: int, k2: int, n2: int) -> dict:
    """Pooled two-proportion z-test, two-sided p-value."""
    p1, p2 = k1 / n1, k2 / n2
    p = (k1 + k2) / (n1 + n2)
    se = math.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))
    z = 0.0 if se == 0 else (p1 - p2) / se
    pv = math.erfc(abs(z) / math.sqrt(2))
    return {"difference_points": 100 * (p1 - p2), "z": z, "p_value": pv}


def pct(v: list[int], q: float) -> int:
    s = sorted(v)
    return s[max(1, math.ceil(q * len(s))) - 1] if s else 0


def wrist_eval(path: str) -> dict:
    r = json.load(open(path))
    eps = r["episodes"]
    n = len(eps)
    k = sum(e["success"] for e in eps)
    lat = r["latencies"]
    cs = lat["control_step_us"]
    ch = lat["chunk_us"]
    return {
        "episodes": n,
        "seeds": [eps[0]["seed"], eps[-1]["seed"]],
        "success": k,
        "success_rate": k / n,
        "wilson95": wilson(k, n),
        "mean_final_coverage": sum(e["final_coverage"] for e in eps) / n,
        "mean_max_coverage": sum(e["max_coverage"] for e in eps) / n,
        "mean_max_reward": sum(min(e["max_coverage"] / 0.95, 1.0) for e in eps) / n,
        "per_seed_success": {str(e["seed"]): e["success"] for e in eps},
        "deadline_ms": r["deadline_us"] / 1000,
        "deadline_misses": r["deadline_misses"],
        "control_steps": r["control_steps"],
        "heap_allocations_during_control": r["heap_allocations_during_control"],
        "blob_bytes": r["blob_bytes"],
        "arena_bytes": r["arena_bytes"],
        "select_action_us": {"p50": pct(cs, 0.5), "p99": pct(cs, 0.99), "max": max(cs)},
        "chunk_us": {"p50": pct(ch, 0.5), "p99": pct(ch, 0.99), "max": max(ch)},
        "action_digest": r["action_digest"],
    }


def lerobot_eval(d: str) -> dict:
    info = json.load(open(os.path.join(d, "eval_info.json")))
    per = info["per_task"][0]["metrics"]["per_episode"]
    n = len(per)
    k = sum(bool(e["success"]) for e in per)
    out = {
        "episodes": n,
        "seeds": [per[0]["seed"], per[-1]["seed"]],
        "success": k,
        "success_rate": k / n,
        "wilson95": wilson(k, n),
        "mean_max_reward": sum(e["max_reward"] for e in per) / n,
        "pc_success_reported": info["overall"]["pc_success"] if "overall" in info else None,
        "per_seed_success": {str(e["seed"]): bool(e["success"]) for e in per},
    }
    # final coverage from the recordings' last reward of each episode (reward = coverage / 0.95
    # below success, so a final reward < 1 gives the final coverage exactly)
    try:
        import pyarrow.parquet as pq

        finals = []
        for env_dir in sorted(glob.glob(os.path.join(d, "recordings", "*", "env_*")), key=lambda p: int(p.rsplit("_", 1)[1])):
            rows = []
            for f in sorted(glob.glob(os.path.join(env_dir, "data", "chunk-*", "*.parquet"))):
                t = pq.read_table(f, columns=["next.reward"]).column("next.reward").to_pylist()
                rows.extend(t)
            if rows:
                finals.append(rows[-1])
        if len(finals) == n:
            out["mean_final_reward"] = sum(finals) / n
    except ImportError:
        pass
    return out


def results(work: str, out: str) -> None:
    ev = os.path.join(work, "eval")
    res = {"evaluations": {}}
    for w in ("f32", "f16", "i8"):
        p = os.path.join(ev, f"wrist-{w}.json")
        if os.path.exists(p):
            res["evaluations"][f"wrist {w}"] = wrist_eval(p)
    lp = os.path.join(ev, "lerobot")
    if os.path.exists(os.path.join(lp, "eval_info.json")):
        res["evaluations"]["LeRobot (PyTorch)"] = lerobot_eval(lp)
    E = res["evaluations"]
    tests = {}
    ref = E.get("LeRobot (PyTorch)")
    for name, e in E.items():
        if not name.startswith("wrist"):
            continue
        if ref:
            t = two_proportion(e["success"], e["episodes"], ref["success"], ref["episodes"])
            # per seed: both succeed, only wrist, only LeRobot, neither
            a, b = e["per_seed_success"], ref["per_seed_success"]
            common = sorted(set(a) & set(b), key=int)
            t["per_seed"] = {
                "seeds": len(common),
                "both": sum(a[k] and b[k] for k in common),
                "only_wrist": sum(a[k] and not b[k] for k in common),
                "only_lerobot": sum(b[k] and not a[k] for k in common),
                "neither": sum(not a[k] and not b[k] for k in common),
            }
            tests[f"{name} vs LeRobot"] = t
        if name != "wrist f32" and "wrist f32" in E:
            f = E["wrist f32"]
            tests[f"{name} vs wrist f32"] = two_proportion(e["success"], e["episodes"], f["success"], f["episodes"])
    res["two_proportion_tests"] = tests
    with open(out, "w") as fh:
        json.dump(res, fh, indent=1)
        fh.write("\n")
    print("| runtime | success | Wilson 95 % | mean final coverage | mean max coverage | mean max reward |")
    print("|---|---|---|---|---|---|")
    for name, e in E.items():
        lo, hi = e["wilson95"]
        fc = e.get("mean_final_coverage")
        mc = e.get("mean_max_coverage")
        print(
            f"| {name} | {e['success']}/{e['episodes']} ({100 * e['success_rate']:.1f} %) | {100 * lo:.1f}–{100 * hi:.1f} % "
            f"| {'' if fc is None else f'{fc:.3f}'} | {'' if mc is None else f'{mc:.3f}'} | {e['mean_max_reward']:.3f} |"
        )
    for k, t in tests.items():
        ps = t.get("per_seed")
        extra = f"; per seed: both {ps['both']}, only wrist {ps['only_wrist']}, only LeRobot {ps['only_lerobot']}, neither {ps['neither']}" if ps else ""
        print(f"{k}: {t['difference_points']:+.1f} points, z {t['z']:+.2f}, p {t['p_value']:.3f}{extra}")
    print(f"wrote {out}")


def loss_plot(log: str, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps, loss = [], []
    for m in re.finditer(r"step:(\d+[KM]?) .*?loss:([0-9.]+)", open(log, errors="replace").read()):
        s = m.group(1)
        mult = {"K": 1000, "M": 1000000}.get(s[-1], 1)
        steps.append(int(s.rstrip("KM")) * mult)
        loss.append(float(m.group(2)))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, loss, lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("training step (batch 64)")
    ax.set_ylabel("diffusion loss (MSE of the predicted noise)")
    ax.set_title("LeRobot 0.7.1 diffusion, Push-T environment state, down_dims 64/128/256")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out} ({len(steps)} points, last loss {loss[-1] if loss else float('nan'):.4f})")


if __name__ == "__main__":
    a = argparse.ArgumentParser()
    a.add_argument("--work")
    a.add_argument("--loss")
    a.add_argument("--out", required=True)
    x = a.parse_args()
    if x.loss:
        loss_plot(x.loss, x.out)
    else:
        results(x.work, x.out)
