"""The table of wrist inside LeRobot (tests/reference/pusht_state.sh plugin).

`--work W --out results.json`: reads W/eval-torch/ and W/eval-wrist/ (lerobot-eval of the PyTorch
checkpoint and of its wrist export, same seeds, one batch each) and W/equivalence.json
(plugin_equivalence.py); writes success with Wilson 95 % intervals, the two-proportion test,
mean max reward, and the side-by-side figures; prints a Markdown table.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pusht_state_results import lerobot_eval, two_proportion  # noqa: E402


def main():
    a = argparse.ArgumentParser()
    a.add_argument("--work", required=True)
    a.add_argument("--out", required=True)
    args = a.parse_args()
    t = lerobot_eval(os.path.join(args.work, "eval-torch"))
    w = lerobot_eval(os.path.join(args.work, "eval-wrist"))
    assert t["seeds"] == w["seeds"] and t["episodes"] == w["episodes"], (t["seeds"], w["seeds"])
    test = two_proportion(w["success"], w["episodes"], t["success"], t["episodes"])
    same = sum(t["per_seed_success"][s] == w["per_seed_success"][s] for s in t["per_seed_success"])
    eq = json.load(open(os.path.join(args.work, "equivalence.json")))
    per = eq.pop("per_episode")
    out = {
        "what": "lerobot-eval of the PyTorch checkpoint and of its wrist blob through lerobot_policy_wrist, same seeds",
        "lerobot_eval": {"torch": t, "wrist": w},
        "wrist_vs_torch": test,
        "per_seed_success_agreement": same,
        "side_by_side": eq,
        "side_by_side_per_episode": per,
    }
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    lo = eq["latency_select_action"]
    print("| | PyTorch (LeRobot 0.7.1) | wrist (plugin) |")
    print("|---|---|---|")
    print(
        f"| lerobot-eval success, seeds {t['seeds'][0]}–{t['seeds'][1]} | {t['success']}/{t['episodes']} "
        f"({100 * t['success_rate']:.1f} %, Wilson {100 * t['wilson95'][0]:.1f}–{100 * t['wilson95'][1]:.1f}) | "
        f"{w['success']}/{w['episodes']} ({100 * w['success_rate']:.1f} %, Wilson {100 * w['wilson95'][0]:.1f}–{100 * w['wilson95'][1]:.1f}) |"
    )
    print(f"| mean max reward | {t['mean_max_reward']:.3f} | {w['mean_max_reward']:.3f} |")
    print(
        f"| select_action, chunk calls (mean / p99 ms) | {lo['torch_chunk']['mean_ms']:.1f} / {lo['torch_chunk']['p99_ms']:.1f} | "
        f"{lo['wrist_chunk']['mean_ms']:.1f} / {lo['wrist_chunk']['p99_ms']:.1f} |"
    )
    print(
        f"| select_action, all calls (mean / p99 ms) | {lo['torch_all']['mean_ms']:.2f} / {lo['torch_all']['p99_ms']:.1f} | "
        f"{lo['wrist_all']['mean_ms']:.2f} / {lo['wrist_all']['p99_ms']:.1f} |"
    )
    print(
        f"\ntwo-proportion test wrist vs PyTorch: {test['difference_points']:+.1f} points, p = {test['p_value']:.2f}; "
        f"per-seed success agrees on {same}/{t['episodes']}"
    )
    d = eq["first_divergence_step"]
    print(
        f"side by side, LeRobot's noise replayed, {eq['episodes']} episodes: first-chunk max error "
        f"{eq['first_chunk_max_abs_error_px']:.2e} px; trajectories within {eq['divergence_tol_px']} px for the whole "
        f"episode in {d['never_within_episode']}/{eq['episodes']}; first divergence of the others: {d['quantiles_of_diverged']}"
    )


if __name__ == "__main__":
    main()
