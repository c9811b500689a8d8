//! Fault injection in the device loop: frames dropped, delayed, zeroed or corrupted, NaN
//! states, overrun control steps, at given rates, from a seeded generator (the same seed gives
//! the same faults at the same steps). The policy runs behind the runtime's guard
//! ([`wrist_runtime::guard`]), which decides what reaches the simulator; each episode reports
//! the faults injected and seen and where every action came from.

use serde::Serialize;
use std::cell::Cell;
use wrist_runtime::guard::{Fault, Source, Verdict};
use wrist_runtime::platform::Clock;

/// Per-step probabilities of each injected fault (at most one per step, drawn in this order).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FaultRates {
    /// The observation does not arrive (`Input::Missing`).
    pub drop: f64,
    /// The sensor delivers the previous observation again (`Input::Stale`).
    pub delay: f64,
    /// Every camera frame is all zeros; a policy without a camera gets an all-zero state and
    /// environment state (a sensor that reports zeros).
    pub zero: f64,
    /// A camera frame arrives one row short; a policy without a camera gets one state value
    /// replaced by 1e6 (a corrupted reading).
    pub corrupt: f64,
    /// One state or environment-state value is NaN.
    pub nan: f64,
    /// The step's compute overran the deadline (the clock the guard reads jumps past it).
    pub overrun: f64,
    /// Seed of the fault generator (with the episode's seed).
    pub seed: u64,
}

impl FaultRates {
    /// Whether any fault is injected.
    pub fn any(&self) -> bool {
        self.drop + self.delay + self.zero + self.corrupt + self.nan + self.overrun > 0.0
    }
}

/// One step's injected fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Injected {
    /// None.
    None,
    /// Observation dropped.
    Drop,
    /// Observation stale.
    Delay,
    /// Frames (or states) zeroed.
    Zero,
    /// A frame short (or a state value huge).
    Corrupt,
    /// A NaN state value, at this index of state ++ environment state.
    Nan(usize),
    /// An overrun.
    Overrun,
}

/// The fault generator of one episode: SplitMix64 over (seed, episode seed).
#[derive(Clone, Debug)]
pub struct Injector {
    rates: FaultRates,
    s: u64,
}

impl Injector {
    /// The generator for the episode reset with `episode_seed`.
    pub fn new(rates: &FaultRates, episode_seed: u64) -> Self {
        Injector {
            rates: rates.clone(),
            s: rates.seed ^ episode_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        }
    }

    fn next_u64(&mut self) -> u64 {
        self.s = self.s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The fault of the next step; `low_dim` is state_dim + env_state_dim.
    pub fn draw(&mut self, low_dim: usize) -> Injected {
        let u = self.uniform();
        let r = &self.rates;
        let mut acc = 0.0;
        let kinds = [
            (r.drop, Injected::Drop),
            (r.delay, Injected::Delay),
            (r.zero, Injected::Zero),
            (r.corrupt, Injected::Corrupt),
            (r.nan, Injected::Nan(0)),
            (r.overrun, Injected::Overrun),
        ];
        for (p, k) in kinds {
            acc += p;
            if u < acc {
                return match k {
                    Injected::Nan(_) => {
                        Injected::Nan((self.next_u64() % low_dim.max(1) as u64) as usize)
                    }
                    k => k,
                };
            }
        }
        Injected::None
    }
}

/// A clock that reads the host clock, plus `extra` µs once `jump` is armed and it has been
/// read once (the guard's step timer then sees the step take `extra` longer).
pub struct JumpClock<'c, C: Clock> {
    base: &'c C,
    extra: u64,
    armed: Cell<bool>,
    reads: Cell<u32>,
}

impl<'c, C: Clock> JumpClock<'c, C> {
    /// Over `base`, jumping by `extra` µs when armed.
    pub fn new(base: &'c C, extra: u64) -> Self {
        JumpClock {
            base,
            extra,
            armed: Cell::new(false),
            reads: Cell::new(0),
        }
    }
    /// Arms (or disarms) the jump for the next step.
    pub fn arm(&self, on: bool) {
        self.armed.set(on);
        self.reads.set(0);
    }
}

impl<C: Clock> Clock for JumpClock<'_, C> {
    fn now_us(&self) -> u64 {
        let n = self.reads.get();
        self.reads.set(n.saturating_add(1));
        let t = self.base.now_us();
        if self.armed.get() && n > 0 {
            t + self.extra
        } else {
            t
        }
    }
}

/// What the guard saw and did in one episode.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultCounts {
    /// Steps with an injected fault.
    pub injected: u32,
    /// Faults the guard reported, by kind.
    pub missing: u32,
    /// Stale observations.
    pub stale: u32,
    /// Wrong sizes.
    pub bad_shape: u32,
    /// Blank frames.
    pub blank: u32,
    /// NaN/inf states.
    pub non_finite: u32,
    /// States out of range.
    pub out_of_range: u32,
    /// Overruns.
    pub overrun: u32,
    /// Non-finite policy outputs.
    pub non_finite_action: u32,
    /// Policy errors.
    pub policy_error: u32,
    /// Integrity faults (steps while latched).
    pub integrity: u32,
    /// Steps whose action came from the policy on a repeated observation.
    pub repeated: u32,
    /// Steps that held the last action.
    pub held: u32,
    /// Steps that sent the safe action.
    pub safe: u32,
    /// Steps with no action (the arm held still).
    pub no_action: u32,
    /// Steps whose action the guard clamped into bounds.
    pub clamped: u32,
    /// Actions that reached the simulator non-finite or outside the bounds (must be 0).
    pub unsafe_actions: u32,
}

impl FaultCounts {
    /// Counts one verdict.
    pub fn add(&mut self, v: &Verdict) {
        match v.fault {
            None => {}
            Some(Fault::FrameMissing) => self.missing += 1,
            Some(Fault::FrameStale) => self.stale += 1,
            Some(Fault::BadShape(_)) => self.bad_shape += 1,
            Some(Fault::FrameBlank { .. }) => self.blank += 1,
            Some(Fault::NonFinite { .. }) => self.non_finite += 1,
            Some(Fault::OutOfRange { .. }) => self.out_of_range += 1,
            Some(Fault::Overrun { .. }) => self.overrun += 1,
            Some(Fault::NonFiniteAction) => self.non_finite_action += 1,
            Some(Fault::Policy(_)) => self.policy_error += 1,
            Some(Fault::Integrity(_)) => self.integrity += 1,
        }
        match v.source {
            Source::Policy => {}
            Source::Repeated => self.repeated += 1,
            Source::Hold => self.held += 1,
            Source::Safe => self.safe += 1,
            Source::None => self.no_action += 1,
        }
        self.clamped += v.clamped as u32;
    }

    /// Sums episodes.
    pub fn total<'e>(it: impl IntoIterator<Item = &'e FaultCounts>) -> FaultCounts {
        let mut t = FaultCounts::default();
        for c in it {
            t.injected += c.injected;
            t.missing += c.missing;
            t.stale += c.stale;
            t.bad_shape += c.bad_shape;
            t.blank += c.blank;
            t.non_finite += c.non_finite;
            t.out_of_range += c.out_of_range;
            t.overrun += c.overrun;
            t.non_finite_action += c.non_finite_action;
            t.policy_error += c.policy_error;
            t.integrity += c.integrity;
            t.repeated += c.repeated;
            t.held += c.held;
            t.safe += c.safe;
            t.no_action += c.no_action;
            t.clamped += c.clamped;
            t.unsafe_actions += c.unsafe_actions;
        }
        t
    }

    /// Faults the guard reported (all kinds).
    pub fn seen(&self) -> u32 {
        self.missing
            + self.stale
            + self.bad_shape
            + self.blank
            + self.non_finite
            + self.out_of_range
            + self.overrun
            + self.non_finite_action
            + self.policy_error
            + self.integrity
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_honoured_and_deterministic() {
        let r = FaultRates {
            drop: 0.05,
            nan: 0.01,
            seed: 3,
            ..Default::default()
        };
        let mut a = Injector::new(&r, 100);
        let mut b = Injector::new(&r, 100);
        let (mut drops, mut nans) = (0, 0);
        let n = 200_000;
        for _ in 0..n {
            let x = a.draw(18);
            assert_eq!(x, b.draw(18));
            match x {
                Injected::Drop => drops += 1,
                Injected::Nan(i) => {
                    assert!(i < 18);
                    nans += 1
                }
                Injected::None => {}
                k => panic!("{k:?} has rate 0"),
            }
        }
        // binomial: 5 % ± 5 sd, 1 % ± 5 sd
        let sd = |p: f64| (p * (1.0 - p) * n as f64).sqrt();
        assert!(
            (drops as f64 - 0.05 * n as f64).abs() < 5.0 * sd(0.05),
            "{drops}"
        );
        assert!(
            (nans as f64 - 0.01 * n as f64).abs() < 5.0 * sd(0.01),
            "{nans}"
        );
        // another episode seed, other faults
        let mut c = Injector::new(&r, 101);
        let mut a = Injector::new(&r, 100);
        assert!((0..1000).any(|_| a.draw(18) != c.draw(18)));
    }
}
