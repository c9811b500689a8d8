//! RePo ("relative pose orthant") class labels of Push-T states, for the neural-collapse report.
//!
//! A label is a 3-vector `(x, y, θ)` binned per axis; the class is `ix·n² + iy·n + iθ` for `n`
//! bins per axis: 2 (signs, 8 classes), 4 (64 classes) or 6 (216 classes).
//!
//! * **Goal-based** ([`goal_relative`]): the goal pose seen from the block. With the block pose
//!   `(p_b, θ_b)` as in the observation state (body origin, angle) and the goal pose
//!   `(p_g, θ_g) = (256, 256, π/4)` ([`GOAL_POSE`]): `(x, y) = R(−θ_b)·(p_g − p_b)`,
//!   `θ = θ_g − θ_b` wrapped to `(−π, π]`.
//! * **Action-based** ([`push_delta`], [`push_end`]): the block's pose change over the driver's
//!   push that starts at step `t`, in the block's frame at `t`: `(x, y) = R(−θ_b(t))·(p_b(e) −
//!   p_b(t))`, `θ = θ_b(e) − θ_b(t)` wrapped, where the push ends at `e = t + horizon` (the
//!   policy's action horizon, `n_action_steps`), extended step by step while the pusher is still
//!   in contact with the block ([`in_contact`]) and cut at the end of the episode.
//!
//! **Bins** are symmetric about 0 (so the 64- and 216-class labels refine the 8 sign classes) and
//! fixed; a value on an edge goes to the upper bin (0 counts as positive). The positive edges:
//!
//! | labelling | bins/axis | x, y edges (px) | θ edges (rad) |
//! |---|---|---|---|
//! | goal | 2 | 0 | 0 |
//! | goal | 4 | ±70 | ±π/2 |
//! | goal | 6 | ±45, ±95 | ±π/3, ±2π/3 |
//! | action | 2 | 0 | 0 |
//! | action | 4 | ±20 | ±0.5 |
//! | action | 6 | ±8, ±48 | ±0.27, ±0.9 |
//!
//! Goal edges are equal-mass bins of gym-pusht's reset distribution (block origin uniform on the
//! integers 100..399, angle uniform in [−π, π)): the median of |x| (and of |y|) is 68.9 px, its
//! terciles 45.2 and 94.5 px (2·10⁶ samples), rounded to 70 / 45, 95; θ is uniform, so its
//! quantile edges are exact. Action edges are the rounded quantiles (median; terciles) of the
//! non-zero |x|, |y| (pooled; median 21.0, terciles 8.2, 47.7 px) and |θ| (median 0.51,
//! terciles 0.27, 0.89 rad) of the push deltas of the MPC expert on the reference seeds 0..49
//! (1645 steps; `firmware-sim nc-report --driver expert --seed 0 --episodes 50 --labels-only`
//! prints them). 624 of those steps (38%) have the block not moving at all over the push (the
//! pusher is on its way): they are exactly 0 and fall into the inner non-negative bin of every
//! axis, i.e. one class.

use crate::env::PushT;
use crate::geom::{AGENT_RADIUS, GOAL_POSE};
use crate::quantile::{quantile, Method};
use core::f64::consts::{FRAC_PI_2, PI};

/// Bins per axis the report uses: 2, 4, 6 (8, 64, 216 classes).
pub const BINS_PER_AXIS: [usize; 3] = [2, 4, 6];
/// Action-based x/y edge (px), 4 bins per axis.
pub const ACTION_XY_4: f64 = 20.0;
/// Action-based x/y edges (px), 6 bins per axis.
pub const ACTION_XY_6: [f64; 2] = [8.0, 48.0];
/// Action-based θ edge (rad), 4 bins per axis.
pub const ACTION_TH_4: f64 = 0.5;
/// Action-based θ edges (rad), 6 bins per axis.
pub const ACTION_TH_6: [f64; 2] = [0.27, 0.9];
/// Distance (px) beyond the pusher radius at which pusher and block still count as in contact.
pub const CONTACT_TOLERANCE: f64 = 0.5;

/// Which relative pose labels a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Labelling {
    /// The goal pose relative to the block.
    Goal,
    /// The block's pose change over the driver's push.
    Action,
}

impl Labelling {
    /// Both, in report order.
    pub const ALL: [Labelling; 2] = [Labelling::Goal, Labelling::Action];
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Labelling::Goal => "goal",
            Labelling::Action => "action",
        }
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let mut w = a % (2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    } else if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

/// `R(−θ)·v`.
fn rotate_back(theta: f64, v: [f64; 2]) -> [f64; 2] {
    let (s, c) = theta.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

/// The block pose `[x, y, θ]` as in the observation state (body origin, angle mod 2π).
pub fn block_pose(env: &PushT) -> [f64; 3] {
    let s = env.state_obs();
    [s[2], s[3], s[4]]
}

/// The goal-based relative pose of a block pose.
pub fn goal_relative(block: [f64; 3]) -> [f64; 3] {
    let xy = rotate_back(block[2], [GOAL_POSE[0] - block[0], GOAL_POSE[1] - block[1]]);
    [xy[0], xy[1], wrap_pi(GOAL_POSE[2] - block[2])]
}

/// The block's pose change from `start` to `end`, in the block frame at `start`.
pub fn push_delta(start: [f64; 3], end: [f64; 3]) -> [f64; 3] {
    let xy = rotate_back(start[2], [end[0] - start[0], end[1] - start[1]]);
    [xy[0], xy[1], wrap_pi(end[2] - start[2])]
}

/// Whether the pusher touches the block: its centre is within `AGENT_RADIUS + CONTACT_TOLERANCE`
/// of the outline of either box.
pub fn in_contact(env: &PushT) -> bool {
    crate::expert::pusher_block_distance(env) <= AGENT_RADIUS + CONTACT_TOLERANCE
}

/// End (state index) of the push that starts at state `t` of an episode whose states
/// `0..contact.len()` have the given contact flags: `t + horizon`, extended while the pusher is in
/// contact, at most the last state.
pub fn push_end(contact: &[bool], t: usize, horizon: usize) -> usize {
    let last = contact.len().saturating_sub(1);
    let mut e = (t + horizon).min(last);
    while e < last && contact[e] {
        e += 1;
    }
    e
}

/// The positive edges of one axis (`axis` 0, 1: x, y; 2: θ) for `bins` per axis.
pub fn positive_edges(l: Labelling, bins: usize, axis: usize) -> &'static [f64] {
    const GOAL_XY: [&[f64]; 3] = [&[], &[70.0], &[45.0, 95.0]];
    const GOAL_TH: [&[f64]; 3] = [&[], &[FRAC_PI_2], &[PI / 3.0, 2.0 * PI / 3.0]];
    const ACT_XY: [&[f64]; 3] = [&[], &[ACTION_XY_4], &ACTION_XY_6];
    const ACT_TH: [&[f64]; 3] = [&[], &[ACTION_TH_4], &ACTION_TH_6];
    let k = match bins {
        2 => 0,
        4 => 1,
        6 => 2,
        _ => panic!("bins per axis must be 2, 4 or 6, got {bins}"),
    };
    match (l, axis == 2) {
        (Labelling::Goal, false) => GOAL_XY[k],
        (Labelling::Goal, true) => GOAL_TH[k],
        (Labelling::Action, false) => ACT_XY[k],
        (Labelling::Action, true) => ACT_TH[k],
    }
}

/// Bin of `v` among `2·(edges.len() + 1)` symmetric bins (edges −e_k…−e_1, 0, e_1…e_k; a value
/// on an edge goes up).
pub fn bin(v: f64, positive: &[f64]) -> usize {
    let k = positive.len();
    let below = if v >= 0.0 {
        k + 1 + positive.iter().filter(|&&e| v >= e).count()
    } else {
        k - positive.iter().filter(|&&e| v < -e).count()
    };
    below.min(2 * k + 1)
}

/// The class of a relative pose among `bins³`.
pub fn class_of(rel: [f64; 3], l: Labelling, bins: usize) -> usize {
    let i = |a: usize| bin(rel[a], positive_edges(l, bins, a));
    (i(0) * bins + i(1)) * bins + i(2)
}

/// Nearest-rank quantile `q` of the absolute values ([`Method::NearestRank`]); NaN for no
/// values.
pub fn abs_quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    quantile(&a, q, Method::NearestRank).expect("not empty")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::np_random::Generator;

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert!((wrap_pi(3.0 * PI / 2.0) + FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_pi(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
        assert_eq!(wrap_pi(0.25), 0.25);
    }

    #[test]
    fn goal_relative_by_hand() {
        // Block at the goal: zero.
        let r = goal_relative(GOAL_POSE);
        assert!(r.iter().all(|v| v.abs() < 1e-12));
        // Block at (156, 256), angle 0: goal 100 px along the block's x axis, θ = π/4.
        let r = goal_relative([156.0, 256.0, 0.0]);
        assert!(
            (r[0] - 100.0).abs() < 1e-12 && r[1].abs() < 1e-12 && (r[2] - PI / 4.0).abs() < 1e-12
        );
        // Block turned by π/2: the same world offset is along the block's −y axis.
        let r = goal_relative([156.0, 256.0, FRAC_PI_2]);
        assert!(r[0].abs() < 1e-12 && (r[1] + 100.0).abs() < 1e-12);
        assert!((r[2] + PI / 4.0).abs() < 1e-12);
    }

    #[test]
    fn push_delta_in_the_start_frame() {
        let d = push_delta([100.0, 100.0, PI], [90.0, 100.0, PI + 0.1]);
        assert!((d[0] - 10.0).abs() < 1e-9 && d[1].abs() < 1e-9 && (d[2] - 0.1).abs() < 1e-12);
        let d = push_delta([0.0, 0.0, 6.2], [0.0, 0.0, 0.1]);
        assert!((d[2] - (0.1 + 2.0 * PI - 6.2)).abs() < 1e-12);
    }

    #[test]
    fn bins_are_symmetric_and_refine_the_signs() {
        let e = [45.0, 95.0];
        let cases = [
            (-200.0, 0),
            (-95.1, 0),
            (-95.0, 1),
            (-45.1, 1),
            (-45.0, 2),
            (-44.9, 2),
            (-1e-9, 2),
            (0.0, 3),
            (44.9, 3),
            (45.0, 4),
            (95.0, 5),
            (1e9, 5),
        ];
        for (v, b) in cases {
            assert_eq!(bin(v, &e), b, "{v}");
        }
        assert_eq!(bin(-0.5, &[]), 0);
        assert_eq!(bin(0.0, &[]), 1);
        for l in Labelling::ALL {
            for bins in BINS_PER_AXIS {
                for r in [[-300.0, 20.0, -3.0], [5.0, -1.0, 0.005], [80.0, 80.0, 1.0]] {
                    let c = class_of(r, l, bins);
                    assert!(c < bins * bins * bins);
                    // The sign class is the finer class's bins halved.
                    let f = [c / (bins * bins), c / bins % bins, c % bins].map(|i| i / (bins / 2));
                    assert_eq!(class_of(r, l, 2), (f[0] * 2 + f[1]) * 2 + f[2]);
                }
            }
        }
    }

    #[test]
    fn goal_edges_split_the_reset_distribution_evenly() {
        let mut g = Generator::from_seed(12345);
        let n = 20_000;
        let mut c216 = [0usize; 216];
        let mut c64 = [0usize; 64];
        for _ in 0..n {
            let s = PushT::sample_reset_state(&mut g);
            let r = goal_relative([s[2], s[3], s[4]]);
            c216[class_of(r, Labelling::Goal, 6)] += 1;
            c64[class_of(r, Labelling::Goal, 4)] += 1;
        }
        // Equal-mass per axis: each of the 4 x-bins holds about a quarter.
        for ix in 0..4 {
            let f = c64[ix * 16..(ix + 1) * 16].iter().sum::<usize>() as f64 / n as f64;
            assert!((f - 0.25).abs() < 0.02, "x bin {ix}: {f}");
        }
        for ix in 0..6 {
            let f = c216[ix * 36..(ix + 1) * 36].iter().sum::<usize>() as f64 / n as f64;
            assert!((f - 1.0 / 6.0).abs() < 0.02, "x bin {ix}: {f}");
        }
    }

    #[test]
    fn push_end_extends_while_in_contact() {
        let c = [false, false, true, true, true, false, false, true, true];
        assert_eq!(push_end(&c, 0, 2), 5);
        assert_eq!(push_end(&c, 0, 1), 1);
        assert_eq!(push_end(&c, 3, 4), 8);
        assert_eq!(push_end(&c, 8, 4), 8);
    }

    #[test]
    fn contact_follows_the_pusher() {
        let mut env = PushT::new();
        env.reset_to_state([50.0, 50.0, 256.0, 256.0, 0.0]);
        assert!(!in_contact(&env));
        // Push the block along the bar's lower face: the pusher ends up touching it.
        for _ in 0..30 {
            env.step([256.0, 250.0]);
        }
        assert!(in_contact(&env));
    }
}
