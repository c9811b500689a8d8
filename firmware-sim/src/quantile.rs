//! Quantiles of samples: the one quantile definition behind every figure the simulator prints or
//! writes (latency percentiles, the expert's figures, the golden checks, RePo's bin edges, the
//! `meta/stats.json` of recorded datasets).
//!
//! [`quantile_by`] is the definition; [`quantile`] applies it to an ascending slice. The
//! [`Method`] says how a quantile falls between the sorted values. Three are in use because each
//! figure is defined by its consumer:
//!
//! * [`Method::Linear`] is numpy's default, which LeRobot uses for a dataset's `q01` … `q99`
//!   statistics; a dataset written here carries the same statistics LeRobot computes for it.
//! * [`Method::NearestRank`] is the textbook percentile: always a sample, never below the share
//!   asked for (the p99 of latencies is a latency that occurred, with at least 99 % of the
//!   samples at or below it).
//! * [`Method::RoundedPosition`] is the sample nearest to numpy's position q·(n − 1); the
//!   gym-pusht fidelity limits ([`crate::golden`]) are stated in it.

/// How a quantile is taken from n ascending values v₀ ≤ … ≤ vₙ₋₁.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// numpy's default (`method="linear"`): at position p = q·(n − 1), vᵢ + f·(vᵢ₊₁ − vᵢ) with
    /// i = ⌊p⌋ and f = p − i (vᵢ itself at the last value).
    Linear,
    /// The nearest-rank percentile: the ⌈q·n⌉-th smallest value (the smallest for q = 0).
    NearestRank,
    /// The value at position q·(n − 1) rounded to the nearest index (halves away from zero).
    RoundedPosition,
}

/// A sample value a quantile can be taken of.
pub trait Sample: Copy {
    /// The value a share `t` (0 ≤ t < 1) of the way from `self` to `hi` ([`Method::Linear`]).
    fn lerp(self, hi: Self, t: f64) -> Self;
}

impl Sample for f64 {
    fn lerp(self, hi: f64, t: f64) -> f64 {
        self + t * (hi - self)
    }
}

impl Sample for u32 {
    /// Interpolated in `f64`, rounded to the nearest integer.
    fn lerp(self, hi: u32, t: f64) -> u32 {
        (self as f64).lerp(hi as f64, t).round() as u32
    }
}

/// The `q`-quantile (0 ≤ q ≤ 1) of `n` ascending values, value i being `at(i)`, by `method`;
/// `None` for no values. Only the values the method needs are asked for, so `at` may look them
/// up in a histogram rather than a sorted copy.
pub fn quantile_by<T: Sample>(
    n: usize,
    q: f64,
    method: Method,
    at: impl Fn(usize) -> T,
) -> Option<T> {
    if n == 0 {
        return None;
    }
    Some(match method {
        Method::Linear => {
            let pos = q * (n - 1) as f64;
            let i = pos.floor() as usize;
            let f = pos - i as f64;
            if i + 1 < n {
                at(i).lerp(at(i + 1), f)
            } else {
                at(i)
            }
        }
        Method::NearestRank => at(((q * n as f64).ceil() as usize).clamp(1, n) - 1),
        Method::RoundedPosition => at(((n - 1) as f64 * q).round() as usize),
    })
}

/// The `q`-quantile of the ascending values `sorted` by `method` ([`quantile_by`]); `None` when
/// it is empty.
pub fn quantile<T: Sample>(sorted: &[T], q: f64, method: Method) -> Option<T> {
    quantile_by(sorted.len(), q, method, |i| sorted[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_on_ten_values() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        // numpy.quantile(range(1, 11), [0, .25, .5, .99, 1])
        let lin: Vec<f64> = [0.0, 0.25, 0.5, 0.99, 1.0]
            .iter()
            .map(|&q| quantile(&v, q, Method::Linear).unwrap())
            .collect();
        assert_eq!([lin[0], lin[1], lin[2], lin[4]], [1.0, 3.25, 5.5, 10.0]);
        assert!((lin[3] - 9.91).abs() < 1e-12);
        let rank = |q| quantile(&v, q, Method::NearestRank).unwrap();
        assert_eq!(
            [rank(0.0), rank(0.5), rank(0.51), rank(1.0)],
            [1.0, 5.0, 6.0, 10.0]
        );
        let round = |q| quantile(&v, q, Method::RoundedPosition).unwrap();
        assert_eq!(
            [round(0.0), round(0.5), round(0.9), round(1.0)],
            [1.0, 6.0, 9.0, 10.0]
        );
        assert_eq!(quantile::<u32>(&[], 0.5, Method::NearestRank), None);
        assert_eq!(quantile(&[2u32, 4], 0.5, Method::Linear), Some(3));
    }
}
