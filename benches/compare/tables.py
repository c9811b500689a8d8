#!/usr/bin/env python3
"""The side-by-side tables of docs/performance.md, generated from benches/compare/results/*.json.

    python3 benches/compare/tables.py                              # print the tables
    python3 benches/compare/tables.py --write docs/performance.md  # replace them in the doc
    python3 benches/compare/tables.py --check docs/performance.md  # exit 1 if the doc's differ

The doc's tables are the text between the lines `<!-- tables:begin -->` and `<!-- tables:end -->`.
Python 3 standard library only; nothing here runs a benchmark (`run.sh` does, and writes the JSON).

What is shown. Every result file is one `run.sh` run (`compare.py`'s JSON: `env`, then per config
the rows of each anchor runtime and of wrist per weight type, at each thread count). A table is one
(CPU, wrist kernel path, thread count); for each config (small, Push-T size) of it the script takes
the latest run, preferring a quiet one (below), so one table may draw on two files (a small run and
a Push-T run made separately). Files are ordered by the date and suffix letter of their name
(2026-12-19 < 2026-12-19b). The CPU is read from `env.processor`, which carries the CPU family and
model since 2026-12-20 (one model name, "AMD EPYC", covers Zen 1 to Zen 4); the files written
before that are named in RECORDED_CPU with the machine recorded for them when they were committed.

Which files are left out, decided by their content (`--list` names each with the reason):
- no kernel path in wrist's rows (`kernel_path`, recorded since 2026-12-15c):
  `2026-12-15-portable-kernels*.json` and `2026-12-15b-padded-trunk-small.json` are builds of
  kernels that have since been replaced (general SIMD kernel only, portable scalar kernels, the
  padded kernel on the trunk only), and without the path a table per path cannot place them;
- not a full side-by-side run: an anchor runtime (PyTorch, ONNX Runtime) or wrist's f32 row
  missing, or a stage missing from one of them;
- no date in the file name (its order against the other runs is unknown);
- superseded: for every config and thread count it holds, a later (or quieter) run of the same
  CPU and path exists. Superseded files stay in results/ for the record.

Quiet: wrist's f32 chunk max/median over the run at most 1.2, the project's own bound (compare.py's
target). A later run that misses it (a disturbed machine) does not displace an earlier one that
meets it; where no run of a config meets it, the latest is shown.
"""
import argparse
import json
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
BEGIN, END = "<!-- tables:begin -->", "<!-- tables:end -->"
LINK_BASE = "../benches/compare/results/"  # from docs/

CONFIGS = [("small", "small"), ("pusht", "Push-T")]
STAGES = ["encoder_1_image", "encoder_2_images", "unet_step", "chunk", "stream_chunk"]
WEIGHTS = ["f32", "f16", "i8"]
# anchor runtimes: JSON key -> name, and the env keys of their versions
ANCHORS = {"ort": "ONNX Runtime", "pytorch": "PyTorch", "tract": "tract"}
SHORT = {"ort": "ORT", "pytorch": "PyTorch", "tract": "tract"}
VERSIONS = [("torch", "PyTorch"), ("lerobot", "LeRobot"), ("onnxruntime", "ONNX Runtime"), ("tract", "tract"),
            ("python", "Python")]
PATHS = {"Avx512": "AVX-512", "Avx2": "AVX2", "Neon": "NEON", "Portable": "portable"}
PATH_ENV = {"Avx512": "avx512", "Avx2": "avx2", "Neon": "neon", "Portable": "portable"}
QUIET = 1.2

# Files written before compare.py recorded the CPU family and model: the machine each ran on, as
# recorded when it was committed (benches/compare/README.md's results table; Zen 1 and Zen 3 are
# both "AMD EPYC" with the same SIMD flags, so their JSON alone cannot tell them apart).
RECORDED_CPU = {
    "2026-12-18-amd-epyc-avx2-padded.json": "Zen 1",
    "2026-12-18-amd-epyc-avx2-i8-loads.json": "Zen 3",
    "2026-12-18-amd-epyc-avx2-threads.json": "Zen 3",
    "2026-12-19-amd-epyc-zen3-avx2-winograd.json": "Zen 3",
    "2026-12-19-amd-epyc-zen3-avx2-winograd-pusht.json": "Zen 3",
    "2026-12-19b-amd-epyc-zen3-avx2-winograd-interleaved.json": "Zen 3",
    "2026-12-20-amd-epyc-zen4-avx512.json": "Zen 4",
    "2026-12-20-amd-epyc-zen4-avx2-forced.json": "Zen 4",
}

# Kernel changes that move the figures, with the date they landed and the paths they touch: a
# table whose runs all predate one says so. Add a line when a kernel change moves the figures.
KERNEL_CHANGES = [
    ("2026-12-19", "the Winograd trunk", {"Avx512", "Avx2", "Neon", "Portable"}),
    ("2026-12-21", "the integer i8 tiles", {"Avx512", "Avx2"}),
]


def slug(heading):
    """GitHub's anchor for a heading."""
    s = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return s.replace(" ", "-")


def name_key(name):
    """(date, suffix) from a file name `YYYY-MM-DD[letter]-...json`, or None."""
    m = re.match(r"(\d{4}-\d{2}-\d{2})([a-z]?)-", name)
    return (m.group(1), m.group(2)) if m else None


def med(row, stage):
    v = row.get(stage) if isinstance(row, dict) else None
    return v.get("median_ms") if isinstance(v, dict) else None


def thread_sets(cfg):
    """(thread count, rows) of one config, lowest count first (compare.py's layout)."""
    yield int(cfg.get("pytorch", {}).get("threads", 1)), cfg
    for n, s in sorted(cfg.get("extra_threads", {}).items(), key=lambda kv: int(kv[0])):
        yield int(n), s


def best_path(simd, path):
    """The path runtime detection takes on a CPU with these SIMD flags (None: not recorded)."""
    if not simd:
        return None
    f = set(simd.split())
    if "avx512f" in f:
        return "Avx512"
    if {"avx2", "fma", "f16c"} <= f:
        return "Avx2"
    if "asimd" in f or "neon" in f:
        return "Neon"
    return "Portable"


def cpu_of(name, env, path):
    """(label, detail) of the CPU a run was made on."""
    proc = env.get("processor", "unknown CPU")
    model = re.sub(r"\((R|TM)\)", "", proc.split(", CPU family")[0]).replace("  ", " ").strip()
    if model == "Intel Xeon Processor":
        model = "Intel Xeon"
    uarch, source = None, ""
    m = re.search(r"CPU family (\d+) model (\d+)", proc)
    if m and "AMD" in proc:
        fam, mod = int(m.group(1)), int(m.group(2))
        if fam == 23:
            uarch = "Zen 1" if mod < 0x30 else "Zen 2"
        elif fam == 25:
            uarch = "Zen 3" if mod < 0x10 or 0x20 <= mod < 0x60 else "Zen 4"
        elif fam == 26:
            uarch = "Zen 5"
    elif name in RECORDED_CPU:
        uarch, source = RECORDED_CPU[name], ": family and model not in this JSON, the machine recorded with it"
    simd = env.get("simd")
    if uarch is None and "AMD" in proc and "avx512f" in (simd or "").split():
        uarch = "(AVX-512: Zen 4 or later)"  # AMD's first AVX-512 cores are Zen 4's
    label = f"{model} {uarch}" if uarch else model
    detail = f"{proc}" + (f" ({uarch}{source})" if uarch and uarch not in proc else "")
    detail += f", {env['cpus']} CPUs" if env.get("cpus") else ""
    detail += f", SIMD: {simd}" if simd else ", SIMD flags not recorded"
    return label, detail


def full_rows(rows):
    """Why a thread set's rows are not a full side-by-side run, or None."""
    for a in ("ort", "pytorch"):
        if a not in rows:
            return f"no {ANCHORS[a]} rows"
    w = rows.get("wrist", {})
    if "f32" not in w:
        return "no wrist f32 row"
    for who, row in [(a, rows[a]) for a in ANCHORS if a in rows] + [(f"wrist {k}", v) for k, v in w.items()]:
        for st in STAGES:
            if med(row, st) is None:
                return f"{who} lacks {st}"
    return None


def load(results_dir):
    """(candidates, skipped): candidates are (file, date key, config, threads, cpu, path, rows, cfg,
    data); skipped are (file, reason)."""
    cands, skipped = [], []
    for p in sorted(results_dir.glob("*.json")):
        d = json.loads(p.read_text())
        key = name_key(p.name)
        env = d.get("env", {})
        paths = {w.get("kernel_path") for c in d.get("configs", {}).values() for _, s in thread_sets(c)
                 for w in s.get("wrist", {}).values()}
        if None in paths or not paths:
            skipped.append((p.name, "wrist's kernel path not recorded (a build of kernels since replaced)"))
            continue
        if key is None:
            skipped.append((p.name, "no date in the file name"))
            continue
        got = 0
        why = None
        for cname, cfg in d.get("configs", {}).items():
            if cname not in dict(CONFIGS):
                continue
            for n, rows in thread_sets(cfg):
                why = full_rows(rows)
                if why:
                    continue
                path = rows["wrist"]["f32"]["kernel_path"]
                label, detail = cpu_of(p.name, env, path)
                cands.append(dict(file=p.name, key=key, config=cname, threads=n, label=label, detail=detail,
                                  path=path, rows=rows, cfg=cfg, data=d))
                got += 1
        if not got:
            skipped.append((p.name, f"not a full side-by-side run ({why or 'no known config'})"))
    return cands, skipped


def quiet(c):
    return c["rows"]["wrist"]["f32"]["chunk"].get("max_over_median", 0) <= QUIET


def pick(cands):
    """{(label, path, threads): {config: candidate}}: per config the latest quiet run, else the latest."""
    best = {}
    for c in cands:
        k = (c["label"], c["path"], c["threads"], c["config"])
        rank = (quiet(c), c["key"], c["file"])
        if k not in best or rank > best[k][0]:
            best[k] = (rank, c)
    tables = {}
    for (label, path, n, cname), (_, c) in best.items():
        tables.setdefault((label, path, n), {})[cname] = c
    return tables


def fmt(x, nd=2):
    return "—" if x is None else f"{x:.{nd}f}"


def ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def rfmt(x):
    return "—" if x is None else f"{x:.2f}×"


def command(c):
    """The run.sh command that reproduces a file's settings (reconstructed from what it records)."""
    d, env = c["data"], c["data"]["env"]
    cfgs = [k for k, _ in CONFIGS if k in d["configs"]]
    parts = []
    forced = best_path(env.get("simd"), c["path"])
    if forced is not None and forced != c["path"]:
        parts.append(f"WRIST_KERNEL_PATH={PATH_ENV[c['path']]}")
    parts.append("CONFIGS=" + ",".join(cfgs))
    ws = sorted({w for k in cfgs for w in d["configs"][k]["wrist"]}, key=WEIGHTS.index)
    if ws != WEIGHTS:
        parts.append("WEIGHTS=" + ",".join(ws))
    counts = env.get("thread_counts") or d["configs"][cfgs[0]].get("threads") or [1]
    if counts != [1]:
        parts.append("THREADS=" + ",".join(map(str, counts)))
    if "small" in d["configs"]:
        parts.append(f"RUNS={d['configs']['small']['runs']}")
    if "pusht" in d["configs"]:
        parts.append(f"PUSHT_RUNS={d['configs']['pusht']['runs']}")
    parts.append(f"WARMUP={d['configs'][cfgs[0]]['warmup']}")
    return " ".join(parts) + " bash benches/compare/run.sh"


def versions(env):
    return ", ".join(f"{n} {env[k]}" for k, n in VERSIONS if env.get(k))


def heading(label, path, n, forced):
    h = f"{label}, {PATHS.get(path, path)} path"
    if forced:
        h += " (forced)"
    if n != 1:
        h += f", {n} threads"
    return h


def table(label, path, n, by_cfg):
    cs = [by_cfg[k] for k, _ in CONFIGS if k in by_cfg]
    env0 = cs[0]["data"]["env"]
    forced = any(best_path(c["data"]["env"].get("simd"), path) not in (None, path) for c in cs)
    h = heading(label, path, n, forced)
    out = [f"### {h}"]
    dates = sorted({c["key"][0] for c in cs})
    how = "forced with `WRIST_KERNEL_PATH`" if forced else "runtime detection"
    files = []
    for c in cs:
        if c["file"] in [f["file"] for f in files]:
            files[[f["file"] for f in files].index(c["file"])]["cfgs"].append(c["config"])
        else:
            files.append(dict(file=c["file"], cfgs=[c["config"]], c=c))
    same_versions = len({versions(f["c"]["data"]["env"]) for f in files}) == 1
    later = [what for day, what, on in KERNEL_CHANGES if path in on and day > dates[-1]]
    out.append((f"**Measured {dates[-1]}, on a build without {' and '.join(later)}, which the "
                "current one has.** " if later else "")
               + f"CPU: {cs[0]['detail']}. wrist kernel path: **{PATHS.get(path, path)}** ({how}); "
               f"{n} thread{'s' if n != 1 else ''}; batch 1; medians, ms."
               + (f" {versions(env0)}." if same_versions else ""))
    for f in files:
        c, env = f["c"], f["c"]["data"]["env"]
        names = " and ".join(dict(CONFIGS)[k] for k in f["cfgs"])
        la = env.get("loadavg_start"), env.get("loadavg_end")
        load = f"; load average {la[0][0]:.2f} → {la[1][0]:.2f}" if la[0] and la[1] else ""
        ver = "" if same_versions else f"; {versions(env)}"
        out.append(f"- {names}: {c['key'][0]}, [`{f['file']}`]({LINK_BASE}{f['file']}){load}{ver}; "
                   f"`{command(c)}`")
    out.append("")
    anchors = [a for a in ANCHORS if all(a in c["rows"] for c in cs)]
    ws = [w for w in WEIGHTS if any(w in c["rows"]["wrist"] for c in cs)]
    hdr = ["stage"] + [ANCHORS[a] for a in anchors] + [f"wrist {w}" for w in ws] + \
          [f"{SHORT[a]} ÷ wrist {' / '.join(ws)}" for a in anchors]
    out.append("| " + " | ".join(hdr) + " |")
    out.append("|" + "---|" * len(hdr))

    def line(what, c, stage, anchor_stage=None):
        r = c["rows"]
        cells = [what] + [fmt(med(r[a], anchor_stage or stage)) for a in anchors]
        cells += [fmt(med(r["wrist"].get(w), stage)) for w in ws]
        for a in anchors:
            cells.append(" / ".join(rfmt(ratio(med(r[a], anchor_stage or stage), med(r["wrist"].get(w), stage)))
                                    for w in ws))
        out.append("| " + " | ".join(cells) + " |")

    for c in cs:
        cn = dict(CONFIGS)[c["config"]]
        steps = c["data"].get("ddim_steps", 10)
        line(f"encoder, 1 image ({cn} run)", c, "encoder_1_image")
        line(f"{cn}: UNet step", c, "unet_step")
        line(f"{cn}: DDIM-{steps} chunk (2 new images)", c, "chunk")
        if c["config"] == "small":
            line(f"{cn}: streaming chunk (1 new image)", c, "stream_chunk")
    out.append("")
    notes = []
    ei = [(dict(CONFIGS)[c["config"]], c["cfg"].get("encoder_interleaved")) for c in cs]
    ei = [(k, e) for k, e in ei if e and e.get("threads", 1) == n]
    if ei:
        notes.append("encoder, 1 image, ORT ÷ wrist f32 over 5 alternating rounds: " + ", ".join(
            f"median {e['ratio_median']:.2f}× (rounds {e['ratio_min']:.2f}–{e['ratio_max']:.2f}×, {k} run)" for k, e in ei))
    mm = ", ".join(f"{c['rows']['wrist']['f32']['chunk']['max_over_median']:.2f} ({dict(CONFIGS)[c['config']]})"
                   for c in cs)
    notes.append(f"wrist f32 chunk max/median {mm}")
    ag = []
    for c in cs:
        a = c["cfg"].get("agreement")
        low = min(t for t, _ in thread_sets(c["cfg"]))
        if a and n == low and isinstance(a.get("wrist_vs_pytorch"), dict):
            ag.append(f"{dict(CONFIGS)[c['config']]}: wrist–PyTorch {a['wrist_vs_pytorch']['chunk_max_abs']:.1e}, "
                      f"wrist–ORT {a['wrist_vs_ort']['chunk_max_abs']:.1e}")
    if ag:
        notes.append("chunk max abs difference " + "; ".join(ag))
    out.append("; ".join(notes) + ".")
    return h, out


def summary(tables):
    out = ["| CPU, wrist path | measured | ORT ÷ wrist: encoder, 1 image, f32 | small chunk, f32 (i8) "
           "| small streaming chunk, f32 (i8) | Push-T-size chunk, f32 (i8) | wrist's Push-T-size chunk, f32 → i8 |",
           "|---|---|---|---|---|---|---|"]
    for (label, path, n), by_cfg, h in tables:
        s, pt = by_cfg.get("small"), by_cfg.get("pusht")
        dates = sorted({c["key"][0] for c in by_cfg.values()})

        def r2(c, st):
            if c is None:
                return "—"
            o, w = c["rows"]["ort"], c["rows"]["wrist"]
            a = rfmt(ratio(med(o, st), med(w["f32"], st)))
            return a + (f" ({rfmt(ratio(med(o, st), med(w['i8'], st)))})" if "i8" in w else "")

        enc = "—"
        e = s or pt
        ei = e["cfg"].get("encoder_interleaved")
        if ei and ei.get("threads", 1) == n:
            enc = f"{rfmt(ei['ratio_median'])} (rounds)"
        else:
            enc = rfmt(ratio(med(e["rows"]["ort"], "encoder_1_image"), med(e["rows"]["wrist"]["f32"], "encoder_1_image")))
        ms = "—"
        if pt is not None and "i8" in pt["rows"]["wrist"]:
            ms = f"{fmt(med(pt['rows']['wrist']['f32'], 'chunk'), 0)} → {fmt(med(pt['rows']['wrist']['i8'], 'chunk'), 0)} ms"
        out.append(f"| [{h}](#{slug(h)}) | {' and '.join(dates)} | {enc} | {r2(s, 'chunk')} | {r2(s, 'stream_chunk')} "
                   f"| {r2(pt, 'chunk')} | {ms} |")
    return out


def generate(results_dir=RESULTS):
    cands, skipped = load(results_dir)
    picked = pick(cands)
    used = {c["file"] for t in picked.values() for c in t.values()}

    latest = {}  # per CPU: its latest run shown, so that a CPU's tables stay together, newest CPU first
    for (label, _, _), by in picked.items():
        latest[label] = max([latest.get(label, ("",))] + [c["key"] for c in by.values()])

    def order(k):
        label, path, n = k
        rank = {"Avx512": 0, "Avx2": 1, "Neon": 2, "Portable": 3}.get(path, 9)
        return (tuple(-int(x) for x in latest[label][0].split("-")), label, rank, n)

    tables = []
    body = []
    for k in sorted(picked, key=order):
        h, lines = table(*k, picked[k])
        tables.append((k, picked[k], h))
        body += lines + [""]
    out = ["<!-- generated by benches/compare/tables.py from benches/compare/results/*.json: edit the script "
           "or rerun it, not this text -->", "",
           "ORT ÷ wrist: ONNX Runtime's f32 median ÷ wrist's median, same run and thread count (above 1: wrist "
           "faster); the encoder as the median of alternating rounds where the run has them; streaming: ORT's "
           "streaming chunk ÷ wrist's.", ""]
    out += summary(tables) + [""] + body
    record = []
    for f in sorted({c["file"] for c in cands} - used):
        by = {}  # the shown file of each of this file's (table, config), and why it was preferred
        for q in cands:
            if q["file"] != f:
                continue
            p = picked[(q["label"], q["path"], q["threads"])][q["config"]]
            why = "a later run" if p["key"] > q["key"] else \
                f"a quieter run: this one's wrist f32 chunk max/median {q['rows']['wrist']['f32']['chunk']['max_over_median']:.2f} > {QUIET}"
            by.setdefault(p["file"], why)
        record.append((f, "superseded by " + ", ".join(f"`{x}` ({w})" for x, w in sorted(by.items()))))
    record += skipped
    out.append(f"{len(record)} other result files in `benches/compare/results/` are not shown (earlier, "
               "noisier or incomplete runs); `python3 benches/compare/tables.py --list` names each and why.")
    if LIST:
        for f, why in sorted(record):
            print(f"{f}: {why}")
    return "\n".join(out) + "\n"


LIST = False


def splice(doc, block):
    if doc.count(BEGIN) != 1 or doc.count(END) != 1 or doc.index(BEGIN) > doc.index(END):
        raise SystemExit(f"expected one {BEGIN} line before one {END} line")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + BEGIN + "\n" + block + END + tail


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="DOC", help="replace the tables between the markers in DOC")
    g.add_argument("--check", metavar="DOC", help="exit 1 if DOC's tables differ from the generated ones")
    ap.add_argument("--results", default=str(RESULTS), help="folder of result JSON files (default: %(default)s)")
    ap.add_argument("--list", action="store_true", help="print the result files not shown, and why")
    a = ap.parse_args(argv)
    global LIST
    LIST = a.list
    block = generate(Path(a.results))
    if a.write:
        p = Path(a.write)
        new = splice(p.read_text(), block)
        p.write_text(new)
        print(f"wrote the tables into {p}")
    elif a.check:
        p = Path(a.check)
        doc = p.read_text()
        if splice(doc, block) != doc:
            print(f"{p}: the tables differ from benches/compare/tables.py's output; run "
                  f"`python3 benches/compare/tables.py --write {p}`", file=sys.stderr)
            return 1
        print(f"{p}: tables up to date")
    else:
        sys.stdout.write(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
