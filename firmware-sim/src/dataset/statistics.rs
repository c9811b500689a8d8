//! The dataset statistics of `meta/stats.json` as LeRobot computes them: per feature and
//! dimension min, max, mean, std (population), q01, q10, q50, q90, q99 (numpy's linear
//! quantile, [`Method::Linear`]) and count, over all frames; images per channel over all pixels,
//! in [0, 1], from 256-bin histograms (exact, at no memory cost).

use crate::quantile::{quantile, quantile_by, Method};
use serde_json::{json, Value};

/// The statistics' names, in the order they are computed (then `count`).
const NAMES: [&str; 9] = [
    "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
];

/// Running statistics of one feature (all values kept for exact quantiles).
#[derive(Default)]
pub(super) struct Acc {
    pub(super) dims: Vec<Vec<f64>>,
}

impl Acc {
    /// Adds one frame's values (one per dimension).
    pub(super) fn push(&mut self, xs: &[f64]) {
        if self.dims.is_empty() {
            self.dims = vec![Vec::new(); xs.len()];
        }
        for (d, x) in self.dims.iter_mut().zip(xs) {
            d.push(*x);
        }
    }
}

/// min/max/mean/std (population)/quantiles of each dimension of `dims`, and `count`.
pub(super) fn stats_of(dims: &[Vec<f64>], count: usize) -> Value {
    let mut o = serde_json::Map::new();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); NAMES.len()];
    for d in dims {
        let mut s = d.clone();
        s.sort_by(|a, b| a.total_cmp(b));
        let n = s.len().max(1) as f64;
        let mean = s.iter().sum::<f64>() / n;
        let var = s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let q = |p: f64| quantile(&s, p, Method::Linear).unwrap_or(0.0);
        let (lo, hi) = (
            s.first().copied().unwrap_or(0.0),
            s.last().copied().unwrap_or(0.0),
        );
        push_row(&mut cols, [lo, hi, mean, var.sqrt()], q);
    }
    for (n, c) in NAMES.iter().zip(cols) {
        o.insert((*n).into(), json!(c));
    }
    o.insert("count".into(), json!([count]));
    Value::Object(o)
}

/// The statistics of one camera from the histograms of its pixel values (one per channel, 256
/// bins), over `total_frames` frames: each value per channel as `[[v]]` (LeRobot's image
/// statistics shape, (3, 1, 1)).
pub(super) fn image_stats(hist: &[[u64; 256]; 3], total_frames: usize) -> Value {
    let mut o = serde_json::Map::new();
    let total: u64 = hist[0].iter().sum();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); NAMES.len()];
    for h in hist {
        let n = total.max(1) as f64;
        let lo = h.iter().position(|&c| c > 0).unwrap_or(0) as f64 / 255.0;
        let hi = h.iter().rposition(|&c| c > 0).unwrap_or(0) as f64 / 255.0;
        let mean = h
            .iter()
            .enumerate()
            .map(|(v, &c)| v as f64 / 255.0 * c as f64)
            .sum::<f64>()
            / n;
        let var = h
            .iter()
            .enumerate()
            .map(|(v, &c)| (v as f64 / 255.0 - mean).powi(2) * c as f64)
            .sum::<f64>()
            / n;
        // The k-th smallest pixel value (0-based), read off the histogram.
        let at = |k: usize| -> f64 {
            let k = k as u64;
            let mut acc = 0u64;
            for (v, &c) in h.iter().enumerate() {
                acc += c;
                if acc > k {
                    return v as f64 / 255.0;
                }
            }
            1.0
        };
        let q = |p: f64| {
            quantile_by(total.max(1) as usize, p, Method::Linear, at).expect("at least one value")
        };
        push_row(&mut cols, [lo, hi, mean, var.sqrt()], q);
    }
    for (n, c) in NAMES.iter().zip(cols) {
        o.insert(
            (*n).into(),
            json!(c.iter().map(|x| json!([[x]])).collect::<Vec<_>>()),
        );
    }
    o.insert("count".into(), json!([total_frames]));
    Value::Object(o)
}

/// Appends one dimension's statistics, in [`NAMES`] order, to `cols`: min, max, mean and std
/// (`moments`), then the quantiles LeRobot records (q01, q10, q50, q90, q99) from `q`.
fn push_row(cols: &mut [Vec<f64>], moments: [f64; 4], q: impl Fn(f64) -> f64) {
    let qs = [0.01, 0.10, 0.50, 0.90, 0.99].map(q);
    for (c, v) in cols.iter_mut().zip(moments.into_iter().chain(qs)) {
        c.push(v);
    }
}
