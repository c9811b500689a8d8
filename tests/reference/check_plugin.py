#!/usr/bin/env python
"""Checks of the lerobot_policy_wrist plugin inside LeRobot 0.7.1 (run by pusht_state.sh plugin;
needs LeRobot, the plugin and the wrist module installed, and the repository's wrist CLI).

usage: check_plugin.py --wrist-bin target/release/wrist --checkpoint models/pusht-state --work DIR
Exits non-zero on the first failed check; prints one line per check.
"""

import argparse
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import torch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--wrist-bin", required=True)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--work", required=True, type=Path)
    a = ap.parse_args()
    w = a.work
    w.mkdir(parents=True, exist_ok=True)

    def cli(*args):
        r = subprocess.run([a.wrist_bin, *map(str, args)], capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"wrist {args}: {r.stderr}")

    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.processor import NormalizerProcessorStep, UnnormalizerProcessorStep
    from lerobot.utils.import_utils import register_third_party_plugins

    import wrist

    register_third_party_plugins()
    assert "wrist" in PreTrainedConfig.get_known_choices(), "the plugin registers the `wrist` type"

    blob = w / "p.blob"
    cli("convert", a.checkpoint, "-o", blob)
    folder = w / "policy"
    shutil.rmtree(folder, ignore_errors=True)
    cli("export-lerobot", blob, folder)

    def load(path):
        cfg = PreTrainedConfig.from_pretrained(path)
        cfg.pretrained_path = Path(path)
        pol = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
        pre, post = make_pre_post_processors(cfg, pretrained_path=path)
        return pol, pre, post

    pol, pre, post = load(folder)
    assert type(pol).__name__ == "WristPolicy"
    for p in (pre, post):
        assert not any(isinstance(s, (NormalizerProcessorStep, UnnormalizerProcessorStep)) for s in p.steps)
    print("ok: lerobot resolves the wrist type; its processors hold no (un)normaliser")

    # a batch of 3 environments equals three single wrist policies on the same inputs and noise
    rng = np.random.default_rng(0)
    st = rng.uniform(50, 450, (3, 2)).astype(np.float32)
    env = rng.uniform(50, 450, (3, 16)).astype(np.float32)
    noise = torch.from_numpy(rng.standard_normal((3, 16, 2), dtype=np.float32))
    batch = pre({"observation.state": torch.from_numpy(st), "observation.environment_state": torch.from_numpy(env)})
    pol.reset()
    got = post(pol.select_action(batch, noise=noise)).numpy()
    assert got.shape == (3, 2), got.shape
    for b in range(3):
        e = wrist.Policy(blob)
        want = e.select_action([], st[b], env[b], noise[b].numpy())
        assert np.array_equal(got[b], want), (b, got[b], want)
    print("ok: a batch of 3 equals three wrist.Policy runs bit for bit")

    # predict_action_chunk (online: the history of select_action) equals the module's window call
    chunk = pol.predict_action_chunk(batch, noise=noise).numpy()
    e = wrist.Policy(blob)
    want = e.predict_chunk([], np.stack([st[0], st[0]]), np.stack([env[0], env[0]]), noise[0].numpy())
    assert np.array_equal(chunk[0], want)
    print("ok: predict_action_chunk equals wrist.Policy.predict_chunk")

    # a config that disagrees with its blob is refused, naming the mismatch
    bad = w / "bad"
    shutil.rmtree(bad, ignore_errors=True)
    shutil.copytree(folder, bad)
    c = json.loads((bad / "config.json").read_text())
    c["input_features"]["observation.environment_state"]["shape"] = [14]
    (bad / "config.json").write_text(json.dumps(c))
    try:
        load(bad)
        raise SystemExit("a config with a 14-value environment state loaded a 16-value blob")
    except ValueError as err:
        assert "observation.environment_state" in str(err), err
        print("ok: a config that disagrees with the blob is refused:", str(err).split(": ", 1)[1][:120])

    # trust: a folder exported with a key loads; the same folder with another key is refused
    cli("keygen", "-o", w / "k")
    cli("keygen", "-o", w / "other")
    cli("sign", blob, "--key", w / "k.key", "--counter", 2, "-o", w / "signed.blob")
    tf = w / "trusted"
    shutil.rmtree(tf, ignore_errors=True)
    cli("export-lerobot", w / "signed.blob", tf, "--trust", w / "k.pub", "--min-counter", 2)
    pol2, _, _ = load(tf)
    assert pol2._engines[0].signer[1] == 2
    c = json.loads((tf / "config.json").read_text())
    shutil.copy(w / "other.pub", tf / c["trusted_keys"][0])
    try:
        load(tf)
        raise SystemExit("a blob signed by an untrusted key loaded")
    except wrist.TrustError as err:
        print("ok: a trusted folder loads; with another key it is refused:", err)

    # noise "wrist": the runtime's seeded generator, deterministic across loads
    wf = w / "wrist-noise"
    shutil.rmtree(wf, ignore_errors=True)
    cli("export-lerobot", blob, wf, "--noise", "wrist", "--seed", 5)
    outs = []
    for _ in range(2):
        p3, pre3, post3 = load(wf)
        p3.reset()
        outs.append(post3(p3.select_action(pre3({"observation.state": torch.from_numpy(st), "observation.environment_state": torch.from_numpy(env)}))).numpy())
    assert np.array_equal(outs[0], outs[1])
    print("ok: noise from the runtime's generator is deterministic")
    print("all plugin checks passed")


if __name__ == "__main__":
    main()
