#!/usr/bin/env python3
"""Numpy reference for the neural-collapse metrics of ``wrist_runtime::nc``.

Computes CDNV, STDNorm, STDAngle and the NC loss directly from their definitions (whole arrays,
no streaming) for fixed feature sets and writes them, with the features and labels, as the JSON
fixture ``tests/fixtures/nc/nc_cases.json`` that ``firmware-sim/tests/nc.rs`` reads.

Definitions and the fixed choices (the same as the module doc of ``firmware-sim/src/nc.rs``):

* class means mu_c, global mean mu over ALL samples, centred means mu~_c = mu_c - mu,
  sigma_c^2 = 1/(M_c - 1) sum ||f - mu_c||^2 (sample variance, summed over features);
* classes with fewer than 2 samples are left out of the three metrics (their samples stay in mu);
* pairs are unordered (c < c'); STDNorm and STDAngle use the population std (ddof=0);
* CDNV = mean over pairs of (sigma_c^2 + sigma_c'^2) / (2 ||mu~_c - mu~_c'||^2);
* STDNorm = std(||mu~_c||) / mean(||mu~_c||); STDAngle = std(cos(mu~_c, mu~_c')) over pairs;
* NC loss = 0.1 CDNV + 10 (STDNorm + STDAngle).

Features are drawn as float32 values (stored exactly as their float64 value in the JSON), so the
Rust test can push the same numbers through the ``f32`` entry point. Metric values whose magnitude
is below 1e-14 are written as exactly 0.0 (the collapsed case).

Run (plain numpy; from the repository root)::

    python tests/reference/nc_reference.py            # writes tests/fixtures/nc/nc_cases.json
"""
import json
import pathlib

import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "fixtures" / "nc" / "nc_cases.json"


def nc_metrics(x, labels, classes):
    x = np.asarray(x, dtype=np.float64)
    labels = np.asarray(labels)
    mu = x.mean(axis=0)
    counts = np.bincount(labels, minlength=classes)
    used = [c for c in range(classes) if counts[c] >= 2]
    means = np.stack([x[labels == c].mean(axis=0) for c in used])
    var = np.array([((x[labels == c] - m) ** 2).sum(axis=1).sum() / (counts[c] - 1)
                    for c, m in zip(used, means)])
    cen = means - mu
    norms = np.linalg.norm(cen, axis=1)
    i, j = np.triu_indices(len(used), k=1)
    d2 = ((cen[i] - cen[j]) ** 2).sum(axis=1)
    cdnv = np.mean((var[i] + var[j]) / (2.0 * d2))
    cos = (cen[i] * cen[j]).sum(axis=1) / (norms[i] * norms[j])
    std_norm = np.std(norms) / np.mean(norms)
    std_angle = np.std(cos)
    return {
        "cdnv": float(cdnv),
        "std_norm": float(std_norm),
        "std_angle": float(std_angle),
        "nc_loss": float(0.1 * cdnv + 10.0 * (std_norm + std_angle)),
        "classes": len(used),
        "singleton_classes": int((counts == 1).sum()),
        "samples": int(len(labels)),
    }


def clean(m):
    return {k: (0.0 if isinstance(v, float) and abs(v) < 1e-14 else v) for k, v in m.items()}


def case(name, x, labels, classes, note):
    x = np.asarray(x, dtype=np.float32)
    m = clean(nc_metrics(x.astype(np.float64), labels, classes))
    return {
        "name": name,
        "note": note,
        "classes": classes,
        "dim": int(x.shape[1]),
        "labels": [int(v) for v in labels],
        "features": [[float(v) for v in row] for row in x.astype(np.float64)],
        "expected": m,
    }


def etf_case():
    # Simplex ETF of 8 classes: e_c - 1/8 in R^8 (dyadic, exact in float32), padded to 12 features,
    # coordinates permuted, shifted by 0.5, scaled by 2; 3 identical samples per class (zero
    # within-class variation). All three metrics are 0.
    c, d = 8, 12
    rng = np.random.default_rng(8)
    perm = rng.permutation(d)
    labels, rows = [], []
    for k in range(c):
        v = np.zeros(d)
        v[:c] = -1.0 / c
        v[k] += 1.0
        v = 2.0 * v[perm] + 0.5
        for _ in range(3):
            rows.append(v)
            labels.append(k)
    order = rng.permutation(len(labels))
    return case("collapsed_simplex_etf", np.array(rows)[order], np.array(labels)[order], c,
                "simplex ETF class means, zero within-class variance: all metrics 0")


def random_case(name, seed, classes, dim, per_class, spread):
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(classes, dim)) * 3.0
    labels = np.repeat(np.arange(classes), per_class)
    rng.shuffle(labels)
    x = centres[labels] + spread * rng.normal(size=(len(labels), dim)) + 1.25
    return case(name, x, labels, classes,
                f"{classes} Gaussian classes, {per_class} samples each, within std {spread}")


def unequal_case():
    rng = np.random.default_rng(3)
    sizes = [2, 3, 11, 1, 0, 6, 25]  # one single-sample class (left out), one empty class
    classes, dim = len(sizes), 5
    centres = rng.normal(size=(classes, dim)) * 2.0
    labels = np.concatenate([np.full(n, k) for k, n in enumerate(sizes)]).astype(int)
    rng.shuffle(labels)
    scale = rng.uniform(0.2, 1.5, size=classes)
    x = centres[labels] + scale[labels, None] * rng.normal(size=(len(labels), dim)) - 7.0
    return case("unequal_sizes", x, labels, classes,
                "class sizes 2,3,11,1,0,6,25 (class 3: one sample, left out; class 4: empty), unequal spreads")


def main():
    cases = [
        etf_case(),
        random_case("random", 1, 5, 6, 8, 1.0),
        random_case("random_27_classes", 27, 27, 8, 4, 2.0),
        unequal_case(),
    ]
    etf = cases[0]["expected"]
    assert etf["cdnv"] == 0.0 and etf["std_norm"] == 0.0 and etf["std_angle"] == 0.0, etf
    OUT.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "generator": "tests/reference/nc_reference.py (numpy " + np.__version__ + ")",
        "cases": cases,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    for c in cases:
        print(c["name"], c["expected"])
    print("->", OUT)


if __name__ == "__main__":
    main()
