#!/usr/bin/env python3
"""wrist / ONNX Runtime / PyTorch side by side on the same weights, one machine, one run.

For each config (``small`` = down_dims 64,128,256; ``pusht`` = 512,1024,2048):

1. ``wrist synth`` writes an untrained LeRobot-format checkpoint (deterministic weights; latency
   does not depend on the values) and ``wrist convert`` turns it into f32 / f16 / i8 blobs
   (DDIM 10 steps).
2. LeRobot 0.6.1 loads the same checkpoint (``DiffusionPolicy.from_pretrained``, sampling with
   DDIM 10 steps as the blobs do) and PyTorch is timed at each thread count n of ``--threads``
   (``torch.set_num_threads(n)``, interop 1, eval, inference_mode): the RGB encoder on 1 and
   on 2 images, one UNet call, and a DDIM-10 chunk = the policy's own
   ``DiffusionModel.generate_actions`` (encoder on the 2 queued images + 10 UNet calls + the
   diffusers DDIM scheduler).
3. The encoder (the ``rgb_encoder`` module, batch 1 and batch 2) and the UNet (one call; inputs
   sample [1, horizon, A], timestep int64 [1], global_cond [1, G]) are exported to ONNX and
   timed in onnxruntime (CPU provider, intra_op_num_threads=n, inter_op_num_threads=1,
   ORT_ENABLE_ALL, ORT_SEQUENTIAL; one set of sessions per n). The ORT chunk = encoder(2
   images) + 10 UNet runs + the DDIM update in numpy (the same float32 formula as diffusers'
   DDIMScheduler.step, eta 0).
4. ``wrist-time --threads n`` times each blob (Rust, std::time::Instant; the kernel thread pool
   of ``wrist_runtime::kernels::set_threads``, the calling thread only for n = 1).
5. Agreement: on one observation (the queue after reset: both slots the same frame) and the same
   noise, PyTorch's global_cond and chunk, ORT's, and ``wrist run``'s (f32 blob) are compared.

Prints one table (rows grouped by config, then thread count) and the target ratios (ORT ÷ wrist
between rows of the same thread count), and writes everything to ``--out`` (JSON): every
measurement row (``pytorch``, ``ort``, ``wrist.<weights>``) has a ``threads`` field; a config's
top-level rows are those of the lowest count, ``extra_threads`` holds the others by count.
Timings are medians. ``benches/compare/run.sh`` is the documented entry point.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CONFIGS = {"small": [64, 128, 256], "pusht": [512, 1024, 2048]}
DDIM_STEPS = 10


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def stats(ms: list[float]) -> dict:
    a = np.sort(np.asarray(ms, dtype=np.float64))
    med = float(np.median(a))
    return {
        "runs": int(a.size),
        "median_ms": med,
        "p90_ms": float(a[min(a.size - 1, int(round(0.9 * (a.size - 1))))]),
        "max_ms": float(a[-1]),
        "min_ms": float(a[0]),
        "mean_ms": float(a.mean()),
        "max_over_median": float(a[-1] / med),
    }


def timeit(fn, runs: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    ms = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1e3)
    return stats(ms)


def run(cmd, **kw):
    log("+", " ".join(str(c) for c in cmd))
    return subprocess.run([str(c) for c in cmd], check=True, **kw)


# ---------------------------------------------------------------------------------------------
# checkpoint + blobs


def make_checkpoint(wrist: Path, work: Path, name: str, weights: list[str]) -> tuple[Path, dict]:
    ck = work / f"{name}-ckpt"
    dims = ",".join(str(d) for d in CONFIGS[name])
    if not (ck / "model.safetensors").exists():
        run([wrist, "synth", "--out", ck, "--down-dims", dims, "--seed", "1"])
    blobs = {}
    for w in weights:
        b = work / f"{name}-{w}.blob"
        if not b.exists():
            run([wrist, "convert", ck, "-o", b, "--ddim-steps", DDIM_STEPS, "--weights", w])
        blobs[w] = b
    return ck, blobs


# ---------------------------------------------------------------------------------------------
# PyTorch


def load_policy(ck: Path):
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    saved = PreTrainedConfig.from_pretrained(str(ck), local_files_only=True)
    saved.device = "cpu"
    cfg = dataclasses.replace(saved, noise_scheduler_type="DDIM", num_inference_steps=DDIM_STEPS)
    policy = DiffusionPolicy.from_pretrained(str(ck), config=cfg, local_files_only=True)
    policy.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ck))
    torch.set_grad_enabled(False)
    return policy, pre, post


def make_inputs(policy, seed: int):
    """Two raw frames/states (u8 HWC, Push-T pixel coordinates) and the initial noise."""
    cfg = policy.config
    C, H, W = next(iter(cfg.image_features.values())).shape
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, size=(cfg.n_obs_steps, H, W, C), dtype=np.uint8)
    states = rng.uniform(20, 500, size=(cfg.n_obs_steps, 2)).astype(np.float32)
    A = cfg.action_feature.shape[0]
    noise = rng.standard_normal((1, cfg.horizon, A), dtype=np.float32)
    return frames, states, noise


def normalised_batch(pre, frames: np.ndarray, states: np.ndarray):
    """LeRobot's preprocessing of each observation, stacked as select_action's queue does."""
    import torch
    from lerobot.envs.utils import preprocess_observation

    imgs, sts = [], []
    for f, s in zip(frames, states):
        b = pre(preprocess_observation({"pixels": f[None], "agent_pos": s[None]}))
        imgs.append(b["observation.image"])  # [1, 3, H, W]
        sts.append(b["observation.state"])  # [1, S]
    return {
        "observation.state": torch.stack(sts, dim=1),  # [1, n_obs, S]
        "observation.images": torch.stack(imgs, dim=1)[:, :, None],  # [1, n_obs, 1, 3, H, W]
    }


def set_torch_threads(n: int) -> int:
    """torch.set_num_threads(n), checked: exits when torch.get_num_threads() differs."""
    import torch

    torch.set_num_threads(n)
    got = torch.get_num_threads()
    if got != n:
        raise SystemExit(f"torch.set_num_threads({n}): torch.get_num_threads() is {got}")
    return got


def time_pytorch(policy, batch, noise, runs, warmup, threads: int) -> dict:
    import torch

    got = set_torch_threads(threads)
    dm = policy.diffusion
    enc = dm.rgb_encoder
    imgs = batch["observation.images"][0, :, 0]  # [n_obs, 3, H, W]
    x1, x2 = imgs[:1].contiguous(), imgs.contiguous()
    gc = dm._prepare_global_conditioning(batch)
    nz = torch.from_numpy(noise)
    dm.noise_scheduler.set_timesteps(DDIM_STEPS)
    t0 = torch.full((1,), int(dm.noise_scheduler.timesteps[0]), dtype=torch.long)
    out = {"threads": threads, "torch_num_threads": got, "torch_num_interop_threads": torch.get_num_interop_threads()}
    with torch.inference_mode():
        out["encoder_1_image"] = timeit(lambda: enc(x1), runs, warmup)
        out["encoder_2_images"] = timeit(lambda: enc(x2), runs, warmup)
        out["unet_step"] = timeit(lambda: dm.unet(nz, t0, global_cond=gc), runs, warmup)
        out["chunk"] = timeit(lambda: dm.generate_actions(batch, noise=nz), runs, warmup)

        def stream():
            f = enc(x1)  # one new frame; the other's features would come from a cache
            g = torch.cat([batch["observation.state"][0, 0], f[0], batch["observation.state"][0, 1], f[0]])[None]
            return dm.conditional_sample(1, global_cond=g, noise=nz)

        out["stream_chunk"] = timeit(stream, runs, warmup)
    if torch.get_num_threads() != threads:  # nothing in between may have changed it
        raise SystemExit(f"torch.get_num_threads() became {torch.get_num_threads()} while timing at {threads}")
    return out


# ---------------------------------------------------------------------------------------------
# ONNX


def export_onnx(policy, batch, work: Path, name: str) -> dict:
    import torch

    dm = policy.diffusion
    imgs = batch["observation.images"][0, :, 0]
    gc = dm._prepare_global_conditioning(batch)
    H, A = policy.config.horizon, policy.config.action_feature.shape[0]

    class Unet(torch.nn.Module):
        def __init__(self, unet):
            super().__init__()
            self.unet = unet

        def forward(self, sample, timestep, global_cond):
            return self.unet(sample, timestep, global_cond=global_cond)

    paths, exporters = {}, {}
    jobs = [
        ("encoder_1", dm.rgb_encoder, (imgs[:1].contiguous(),), ["image"], ["features"]),
        ("encoder_2", dm.rgb_encoder, (imgs.contiguous(),), ["image"], ["features"]),
        (
            "unet",
            Unet(dm.unet).eval(),
            (torch.zeros(1, H, A), torch.tensor([99], dtype=torch.long), gc),
            ["sample", "timestep", "global_cond"],
            ["model_output"],
        ),
    ]
    for tag, mod, args, ins, outs in jobs:
        p = work / f"{name}-{tag}.onnx"
        paths[tag] = p
        if p.exists():
            exporters[tag] = "cached file"
            continue
        log(f"exporting {p.name}")
        try:  # torch.export-based exporter (torch's default since 2.9), with its graph optimiser
            torch.onnx.export(mod, args, str(p), dynamo=True, input_names=ins, output_names=outs,
                              external_data=True, optimize=True)
            exporters[tag] = "dynamo"
        except Exception as e:  # noqa: BLE001
            log(f"  dynamo exporter failed ({e}); using the TorchScript exporter")
            torch.onnx.export(mod, args, str(p), dynamo=False, opset_version=17,
                              input_names=ins, output_names=outs, do_constant_folding=True)
            exporters[tag] = "torchscript"
    return paths, exporters


def ort_sessions(paths: dict, threads: int) -> dict:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return {k: ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"]) for k, p in paths.items()}


def ddim_tables(policy):
    sch = policy.diffusion.noise_scheduler
    sch.set_timesteps(DDIM_STEPS)
    ac = sch.alphas_cumprod.numpy().astype(np.float32)
    ratio = sch.config.num_train_timesteps // DDIM_STEPS
    steps = []
    for t in [int(t) for t in sch.timesteps]:
        prev = t - ratio
        a_t = np.float32(ac[t])
        a_prev = np.float32(ac[prev]) if prev >= 0 else np.float32(sch.final_alpha_cumprod)
        steps.append((t, a_t, a_prev))
    clip = float(sch.config.clip_sample_range) if sch.config.clip_sample else None
    assert sch.config.prediction_type == "epsilon"
    return steps, clip


def ddim_step(x, eps, a_t, a_prev, clip):
    """diffusers DDIMScheduler.step, eta 0, epsilon prediction, float32."""
    x0 = (x - np.sqrt(np.float32(1) - a_t) * eps) / np.sqrt(a_t)
    if clip is not None:
        x0 = np.clip(x0, -clip, clip)
    return np.sqrt(a_prev) * x0 + np.sqrt(np.float32(1) - a_prev) * eps


class OrtPolicy:
    def __init__(self, sess, policy):
        self.s = sess
        self.steps, self.clip = ddim_tables(policy)
        self.tsteps = [np.array([t], dtype=np.int64) for t, _, _ in self.steps]

    def enc(self, x):
        k = "encoder_1" if x.shape[0] == 1 else "encoder_2"
        return self.s[k].run(None, {"image": x})[0]

    def unet(self, x, t, gc):
        return self.s["unet"].run(None, {"sample": x, "timestep": t, "global_cond": gc})[0]

    def denoise(self, gc, noise):
        x = noise
        for (_, a_t, a_prev), t in zip(self.steps, self.tsteps):
            x = ddim_step(x, self.unet(x, t, gc), a_t, a_prev, self.clip).astype(np.float32)
        return x

    def chunk(self, imgs, states, noise):
        f = self.enc(imgs)  # [n_obs, F]
        gc = np.concatenate([np.concatenate([states[i], f[i]]) for i in range(f.shape[0])])[None]
        return self.denoise(gc.astype(np.float32), noise), gc

    def stream_chunk(self, img1, states, noise):
        f = self.enc(img1)[0]
        gc = np.concatenate([states[0], f, states[1], f])[None].astype(np.float32)
        return self.denoise(gc, noise)


def time_ort(op: OrtPolicy, batch, gc, noise, runs, warmup, threads: int) -> dict:
    imgs = batch["observation.images"][0, :, 0].numpy()
    x1, x2 = np.ascontiguousarray(imgs[:1]), np.ascontiguousarray(imgs)
    st = batch["observation.state"][0].numpy()
    gcn = gc.numpy()
    t0 = op.tsteps[0]
    return {
        "threads": threads,
        "encoder_1_image": timeit(lambda: op.enc(x1), runs, warmup),
        "encoder_2_images": timeit(lambda: op.enc(x2), runs, warmup),
        "unet_step": timeit(lambda: op.unet(noise, t0, gcn), runs, warmup),
        "chunk": timeit(lambda: op.chunk(x2, st, noise), runs, warmup),
        "stream_chunk": timeit(lambda: op.stream_chunk(x1, st, noise), runs, warmup),
    }


# ---------------------------------------------------------------------------------------------
# agreement


def agreement(policy, pre, op: OrtPolicy, wrist: Path, blob: Path, work: Path, name: str, seed: int) -> dict:
    """One chunk after reset (both queue slots = frame 0) in PyTorch, ORT and `wrist run`."""
    import torch
    from safetensors.numpy import load_file, save_file

    frames, states, noise = make_inputs(policy, seed)
    f0, s0 = frames[:1].repeat(2, 0), states[:1].repeat(2, 0)
    batch = normalised_batch(pre, f0, s0)
    dm = policy.diffusion
    with torch.inference_mode():
        gc_pt = dm._prepare_global_conditioning(batch)
        ch_pt = dm.conditional_sample(1, global_cond=gc_pt, noise=torch.from_numpy(noise)).numpy()
    gc_pt = gc_pt.numpy()
    imgs = batch["observation.images"][0, :, 0].numpy()
    ch_ort, gc_ort = op.chunk(np.ascontiguousarray(imgs), batch["observation.state"][0].numpy(), noise)
    res = {"seed": seed, "pytorch_vs_ort": {
        "global_cond_max_abs": float(np.abs(gc_pt - gc_ort).max()),
        "chunk_max_abs": float(np.abs(ch_pt - ch_ort).max()),
    }}
    io_in, io_out = work / f"{name}-agree-in.safetensors", work / f"{name}-agree-out.safetensors"
    save_file({"obs.image": frames[:1].copy(), "obs.state": states[:1].copy(), "noise": noise.copy()},
              str(io_in), metadata={"ddim_steps": str(DDIM_STEPS)})
    try:
        run([wrist, "run", blob, "--inputs", io_in, "--out", io_out], stdout=subprocess.DEVNULL)
        o = load_file(str(io_out))
        ch_w, gc_w = o["chunk"][0], o["global_cond"][0]
        res["wrist_vs_pytorch"] = {
            "global_cond_max_abs": float(np.abs(gc_w - gc_pt[0]).max()),
            "chunk_max_abs": float(np.abs(ch_w - ch_pt[0]).max()),
        }
        res["wrist_vs_ort"] = {
            "global_cond_max_abs": float(np.abs(gc_w - gc_ort[0]).max()),
            "chunk_max_abs": float(np.abs(ch_w - ch_ort[0]).max()),
        }
    except subprocess.CalledProcessError as e:
        res["wrist_vs_pytorch"] = f"wrist run failed: {e}"
    res["chunk_abs_max"] = float(np.abs(ch_pt).max())
    tol = 1e-3  # float32 paths with different summation orders over a 10-step loop
    res["tolerance"] = tol
    res["agree"] = all(
        v <= tol for k in ("pytorch_vs_ort", "wrist_vs_pytorch", "wrist_vs_ort")
        if isinstance(res.get(k), dict) for v in res[k].values()
    ) and isinstance(res.get("wrist_vs_pytorch"), dict)
    return res


# ---------------------------------------------------------------------------------------------


def wrist_time(bin_: Path, blob: Path, runs: int, warmup: int, threads: int) -> dict:
    p = run([bin_, "--blob", blob, "--runs", runs, "--warmup", warmup, "--threads", threads],
            stdout=subprocess.PIPE, text=True)
    d = json.loads(p.stdout)
    if d.get("threads") != threads:  # wrist-time exits 2 itself when the pool gives fewer
        raise SystemExit(f"wrist-time --threads {threads} reports threads {d.get('threads')!r}")
    return d


ENC_ROUNDS = 5


def interleaved_encoder(op: OrtPolicy, batch, wtime: Path, blob: Path, runs: int, warmup: int,
                        threads: int) -> dict:
    """The one-image encoder of ORT and of wrist's f32 blob in alternating rounds (ORT, then
    ``wrist-time --only encoder``, ENC_ROUNDS times), so that a slow stretch of a shared machine
    falls on both: the per-round ratios and their median."""
    imgs = batch["observation.images"][0, :, 0].numpy()
    x1 = np.ascontiguousarray(imgs[:1])
    per = max(5, runs // 2)
    rounds = []
    for _ in range(ENC_ROUNDS):
        o = timeit(lambda: op.enc(x1), per, warmup)["median_ms"]
        p = run([wtime, "--blob", blob, "--runs", per, "--warmup", warmup, "--threads", threads,
                 "--only", "encoder"], stdout=subprocess.PIPE, text=True)
        w = json.loads(p.stdout)["encoder_1_image"]["median_ms"]
        rounds.append({"ort_ms": o, "wrist_f32_ms": w, "ratio": o / w})
    rs = sorted(x["ratio"] for x in rounds)
    return {"threads": threads, "runs_per_round": per, "rounds": rounds, "ratio_median": float(np.median(rs)),
            "ratio_min": rs[0], "ratio_max": rs[-1]}


def parse_threads(s: str) -> list[int]:
    """'1,2' -> [1, 2]: distinct counts >= 1, ascending (the first is a config's top-level rows)."""
    try:
        counts = sorted({int(t) for t in s.split(",") if t.strip()})
    except ValueError:
        raise SystemExit(f"--threads {s!r}: expected a comma list of thread counts, e.g. 1,2") from None
    if not counts or counts[0] < 1:
        raise SystemExit(f"--threads {s!r}: expected a comma list of counts >= 1, e.g. 1,2")
    return counts


def fmt(v):
    return f"{v:9.2f}" if isinstance(v, (int, float)) else f"{'-':>9}"


def ratio(num, den):
    return num / den if num and den else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default="small,pusht", help="comma list of small,pusht")
    ap.add_argument("--weights", default="f32,f16,i8", help="wrist blob weight types")
    ap.add_argument("--runs", type=int, default=100, help="timed runs per measurement, small config")
    ap.add_argument("--pusht-runs", type=int, default=10, help="timed runs per measurement, pusht config")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--work", default=os.environ.get("WORK", "/tmp/wrist-compare"), help="scratch folder")
    ap.add_argument("--bin", required=True, help="folder with the release `wrist` and `wrist-time` binaries")
    ap.add_argument("--out", default=None, help="JSON results (default WORK/results.json)")
    ap.add_argument("--seed", type=int, default=7, help="inputs seed")
    ap.add_argument("--threads", default="1",
                    help="comma list of thread counts; every runtime is timed at each (default 1)")
    args = ap.parse_args(argv)
    counts = parse_threads(args.threads)

    import onnxruntime
    import torch
    import lerobot

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    bin_ = Path(args.bin)
    wrist, wtime = bin_ / "wrist", bin_ / "wrist-time"
    weights = [w for w in args.weights.split(",") if w]
    torch.set_num_interop_threads(1)
    set_torch_threads(counts[0])
    if counts[-1] > (os.cpu_count() or 1):
        log(f"warning: {counts[-1]} threads on {os.cpu_count()} CPUs")
    env = {
        "machine": platform.machine(), "processor": cpu_model(), "simd": simd_features(), "cpus": os.cpu_count(),
        "python": platform.python_version(), "torch": torch.__version__, "lerobot": lerobot.__version__,
        "onnxruntime": onnxruntime.__version__, "numpy": np.__version__,
        "threads": "1 (torch.set_num_threads(1); ORT intra/inter 1; wrist single-threaded)" if counts == [1] else
        f"{','.join(map(str, counts))}, each row's `threads` = n (torch.set_num_threads(n), interop 1; "
        "ORT intra n, inter 1, sequential; wrist-time --threads n)",
        "thread_counts": counts,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "mkl_num_threads": os.environ.get("MKL_NUM_THREADS"),
        "loadavg_start": os.getloadavg(),
    }
    results = {"env": env, "ddim_steps": DDIM_STEPS, "configs": {}}
    for name in [c for c in args.configs.split(",") if c]:
        runs = args.runs if name == "small" else args.pusht_runs
        log(f"== {name} {CONFIGS[name]}: {runs} runs, warm-up {args.warmup}")
        ck, blobs = make_checkpoint(wrist, work, name, weights)
        policy, pre, _ = load_policy(ck)
        frames, states, noise = make_inputs(policy, args.seed)
        batch = normalised_batch(pre, frames, states)
        gc = policy.diffusion._prepare_global_conditioning(batch)
        paths, exporters = export_onnx(policy, batch, work, name)
        r = {"down_dims": CONFIGS[name], "runs": runs, "warmup": args.warmup, "onnx_exporter": exporters}
        if len(counts) > 1:
            r["threads"] = counts
        # one set of rows per thread count: {"pytorch": ..., "ort": ..., "wrist": {weights: ...}}
        sets = {n: {} for n in counts}
        for n in counts:
            op = OrtPolicy(ort_sessions(paths, n), policy)
            if n == counts[0]:
                set_torch_threads(n)
                r["agreement"] = agreement(policy, pre, op, wrist, blobs.get("f32", next(iter(blobs.values()))),
                                           work, name, args.seed + 1)
                log("agreement:", json.dumps(r["agreement"]))
            log(f"timing PyTorch, {n} thread(s)")
            sets[n]["pytorch"] = time_pytorch(policy, batch, noise, runs, args.warmup, n)
            log(f"timing ONNX Runtime, {n} thread(s)")
            sets[n]["ort"] = time_ort(op, batch, gc, noise, runs, args.warmup, n)
            if n == counts[0] and "f32" in blobs:
                log(f"encoder, ONNX Runtime and wrist f32 in {ENC_ROUNDS} alternating rounds")
                r["encoder_interleaved"] = interleaved_encoder(op, batch, wtime, blobs["f32"], runs, args.warmup, n)
            del op
        del policy
        for w, b in blobs.items():
            for n in counts:
                log(f"timing wrist {w}, {n} thread(s)")
                sets[n].setdefault("wrist", {})[w] = wrist_time(wtime, b, runs, args.warmup, n)
        r.update(sets[counts[0]])
        if len(counts) > 1:
            r["extra_threads"] = {str(n): sets[n] for n in counts[1:]}
        results["configs"][name] = r
        # free the big files of the full size early
        for p in paths.values():
            if name == "pusht":
                for q in work.glob(p.name + "*"):
                    q.unlink()
    env["loadavg_end"] = os.getloadavg()
    env["wrist_kernel_path"] = ",".join(sorted({t.get("kernel_path", "?") for c in results["configs"].values()
                                                 for _, s in thread_sets(c) for t in s["wrist"].values()}))
    results["targets"] = targets(results)
    out = Path(args.out) if args.out else work / "results.json"
    out.write_text(json.dumps(results, indent=1))
    print_table(results)
    print(f"\nJSON: {out}")


def simd_features() -> str:
    """The SIMD features of this CPU that wrist's kernel paths use (from /proc/cpuinfo)."""
    want = ["sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "asimd", "neon"]
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                have = set(line.split(":", 1)[1].split())
                return " ".join(f for f in want if f in have) or "none of " + " ".join(want)
    except OSError:
        pass
    return "unknown"


def cpu_model() -> str:
    """The CPU's model name, with its family and model numbers where /proc/cpuinfo has them: one
    model name ("AMD EPYC") covers several microarchitectures (family 23 is Zen 1/2, family 25
    model 1 Zen 3, model 17 Zen 4)."""
    fields = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "cpu family", "model") and key not in fields:
                fields[key] = value.strip()
            if not line.strip() and fields:
                break
    except OSError:
        pass
    name = fields.get("model name") or platform.processor()
    if "cpu family" in fields and "model" in fields:
        return f"{name}, CPU family {fields['cpu family']} model {fields['model']}"
    return name


def med(d, key):
    v = d.get(key)
    return v["median_ms"] if isinstance(v, dict) else None


def thread_sets(r):
    """(thread count, {"pytorch", "ort", "wrist"}) of one config, lowest count first: the
    config's top-level rows, then `extra_threads` (JSON without `threads` fields: 1 thread)."""
    yield r["pytorch"].get("threads", 1), r
    for n, s in sorted(r.get("extra_threads", {}).items(), key=lambda kv: int(kv[0])):
        yield int(n), s


def rows(results):
    for name, r in results["configs"].items():
        for n, s in thread_sets(r):
            for rt in ("pytorch", "ort"):
                yield name, n, rt, "f32", s[rt]
            for w, d in s["wrist"].items():
                yield name, n, "wrist", w, d


# The targets, ORT f32 median / wrist median: (what, config or None for every config, weights,
# ORT column, wrist column, need).
RATIO_TARGETS = [
    ("encoder, one 84x84 image, f32 (stretch 1.3)", None, "f32", "encoder_1_image", "encoder_1_image", 1.0),
    ("DDIM-10 chunk, f32", None, "f32", "chunk", "chunk", 1.2),
    ("DDIM-10 chunk, i8", "small", "i8", "chunk", "chunk", 1.5),
    ("DDIM-10 chunk, i8", "pusht", "i8", "chunk", "chunk", 2.5),
    ("streaming chunk against ORT's streaming chunk, f32", "small", "f32", "stream_chunk", "stream_chunk", 1.2),
    ("streaming chunk against ORT's streaming chunk, i8", "small", "i8", "stream_chunk", "stream_chunk", 1.8),
]
STAGES = ["encoder_1_image", "encoder_2_images", "unet_step", "chunk", "stream_chunk"]


def targets(results) -> list:
    c = results["configs"]
    out = []

    def add(what, cfg, n, num, den, need):
        r = ratio(num, den)
        out.append({"target": what, "config": cfg, "threads": n, "ratio": r, "need": need,
                    "pass": (r is not None and r >= need)})

    # ORT and wrist rows of the same thread count only
    for cfg in c:
        for n, s in thread_sets(c[cfg]):
            ort = s["ort"]
            w = s["wrist"]
            for what, only, wt, ocol, wcol, need in RATIO_TARGETS:
                if (only is None or only == cfg) and wt in w:
                    add(f"{what} (ORT / wrist)", cfg, n, med(ort, ocol), med(w[wt], wcol), need)
            ei = c[cfg].get("encoder_interleaved")
            if "f32" in w and ei is not None and n == ei["threads"]:
                out.append({"target": f"encoder, one image, {ENC_ROUNDS} alternating rounds (median of the "
                                      "rounds' ORT / wrist f32; stretch 1.3)", "config": cfg, "threads": n,
                            "ratio": ei["ratio_median"], "need": 1.0, "pass": ei["ratio_median"] >= 1.0})
            # quantised weights at most as slow as f32, stage by stage
            for wt in ("f16", "i8"):
                if wt in w and "f32" in w:
                    for st in STAGES:
                        if med(w[wt], st) is not None:
                            add(f"{st}, {wt} at most as slow as f32 (wrist f32 / wrist {wt})", cfg, n,
                                med(w["f32"], st), med(w[wt], st), 1.0)
            if "f32" in w:
                mm = w["f32"]["chunk"]["max_over_median"]
                out.append({"target": "max/median wall time of a chunk <= 1.2 (wrist f32)", "config": cfg,
                            "threads": n, "ratio": mm, "need": 1.2, "pass": mm <= 1.2, "lower_is_better": True})
    return out


def print_table(results):
    env = results["env"]
    counts = env.get("thread_counts", [1])
    thr = "single thread" if counts == [1] else f"threads {','.join(map(str, counts))} (column `threads`)"
    print(f"\nmachine: {env['processor']} ({env['cpus']} CPUs; SIMD: {env.get('simd', '?')}; wrist kernel path: "
          f"{env.get('wrist_kernel_path', '?')}), {thr}, batch 1, medians in ms; "
          f"load average {env['loadavg_start'][0]:.2f} at start, {env['loadavg_end'][0]:.2f} at end")
    print(f"torch {env['torch']}, lerobot {env['lerobot']}, onnxruntime {env['onnxruntime']}; DDIM {results['ddim_steps']} steps")
    hdr = ["config", "threads", "runtime", "weights", "enc 1 img", "enc 2 img", "UNet step", "chunk", "stream chunk",
           "chunk max/med"]
    wid = [max(9, len(h)) for h in hdr]
    print("\n| " + " | ".join(f"{h:>{k}}" for h, k in zip(hdr, wid)) + " |")
    print("|" + "|".join("-" * (k + 1) + ":" for k in wid) + "|")
    for name, n, rt, w, d in rows(results):
        ch = d.get("chunk", {})
        mm = ch.get("max_over_median") if isinstance(ch, dict) else None
        cells = [name, n, rt, w, fmt(med(d, "encoder_1_image")), fmt(med(d, "encoder_2_images")),
                 fmt(med(d, "unet_step")), fmt(med(d, "chunk")), fmt(med(d, "stream_chunk")), fmt(mm)]
        print("| " + " | ".join(f"{c:>{k}}" for c, k in zip(cells, wid)) + " |")
    print("\nratios vs ORT (f32, same run, same thread count):")
    for t in results["targets"]:
        r = "n/a" if t["ratio"] is None else f"{t['ratio']:.3f}"
        cmp_ = "<=" if t.get("lower_is_better") else ">="
        print(f"  [{'PASS' if t['pass'] else 'FAIL'}] {t['config']:>5}, {t.get('threads', 1)} thread(s): {t['target']}: "
              f"{r} (need {cmp_} {t['need']})")
    for name, r in results["configs"].items():
        ei = r.get("encoder_interleaved")
        if ei:
            rr = ", ".join(f"{x['ort_ms']:.2f}/{x['wrist_f32_ms']:.2f}" for x in ei["rounds"])
            print(f"  {name}: encoder rounds (ORT ms / wrist f32 ms, {ei['runs_per_round']} runs each): {rr}; "
                  f"ratio median {ei['ratio_median']:.3f} [{ei['ratio_min']:.3f}, {ei['ratio_max']:.3f}]")
    if len(counts) > 1:
        print(f"\nthread scaling (chunk median at {counts[0]} thread(s) / at n):")
        by = {}  # (config, runtime, weights) -> {threads: chunk median}
        for name, n, rt, w, d in rows(results):
            by.setdefault((name, rt, w), {})[n] = med(d, "chunk")
        for (name, rt, w), m in by.items():
            parts = []
            for n in counts[1:]:
                x = ratio(m.get(counts[0]), m.get(n))
                parts.append(f"{n} threads {'n/a' if x is None else f'{x:.2f}x'}")
            print(f"  {name:>5} {rt:>7} {w:>3}: " + ", ".join(parts))
    print("\nagreement (max abs difference, normalised units; same checkpoint, same inputs and noise):")
    for name, r in results["configs"].items():
        a = r["agreement"]
        print(f"  {name}: {'OK' if a['agree'] else 'MISMATCH'} (tolerance {a['tolerance']}, |chunk| max {a['chunk_abs_max']:.3f})")
        for k in ("pytorch_vs_ort", "wrist_vs_pytorch", "wrist_vs_ort"):
            v = a.get(k)
            if isinstance(v, dict):
                print(f"    {k}: global_cond {v['global_cond_max_abs']:.3g}, chunk {v['chunk_max_abs']:.3g}")
            elif v is not None:
                print(f"    {k}: {v}")


if __name__ == "__main__":
    main()
