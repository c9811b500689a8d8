//! The guard: what the controller sends the arm when an observation is missing, late or
//! malformed, a state is not finite or far outside what the policy was trained on, a control
//! step overran, the policy fails, or the weights changed in memory.
//!
//! [`Guard::tick`] never returns an error and never panics: every control step gets a
//! [`Verdict`] (where the action came from, and the fault if there was one) and, except for
//! [`Source::None`], an action that is finite and inside the action bounds. The behaviour, per
//! fault:
//!
//! | fault | first `max_repeats` steps | after that |
//! |---|---|---|
//! | frame missing or stale (the caller says so: [`Input::Missing`], [`Input::Stale`]), wrong number or size of frames or states, a blank frame (every byte equal), a state or environment state that is NaN/±inf or outside the training range by more than the margin | the policy runs on the last valid observation again ([`Policy::select_action_repeat`]: the queues advance as LeRobot's would), [`Source::Repeated`] | the guard stops: the fallback action ([`Source::Hold`] the last action sent, or [`Source::Safe`] the configured safe action) until a valid observation arrives; then the policy is reset (its queues held stale observations) and runs on it |
//! | the control step overran its deadline ([`GuardConfig::deadline_us`]) | the action is sent, flagged [`Fault::Overrun`] | after `max_overruns` consecutive overruns, the fallback action instead, until a step is on time |
//! | the policy returned an error or a non-finite action | the fallback action; the policy is reset at the next valid observation | |
//! | the integrity re-check found a changed byte ([`crate::integrity`]) | the fallback action, latched: the policy never runs again on these weights (reload the blob) | |
//!
//! Before any action was sent, the hold fallback has nothing to hold: without a safe action the
//! verdict is [`Source::None`] and `action` is not written (the controller keeps the arm where
//! it is). Every action sent is clamped into the bounds: [`GuardConfig::action_bounds`] when
//! given, else the ones the blob carries: the unnormalised image of `±clip_sample_range` when
//! the sampler clips (the only actions the policy can produce), else the action statistics'
//! range (MIN_MAX / quantile normalisation); a blob with neither needs explicit bounds.
#![forbid(unsafe_code)]

use crate::config::{ModelConfig, Norm, MAX_BLOCKS, MAX_VEC_DIM};
use crate::error::Error;
use crate::integrity::Scrubber;
use crate::normalize::{normalize, unnormalize};
use crate::platform::Clock;
use crate::policy::{check_obs, Observation, Policy, StepInfo};

/// A control step's observation, as the controller's sensors delivered it.
#[derive(Clone, Copy, Debug)]
pub enum Input<'b> {
    /// A new observation (checked by the guard before the policy sees it).
    Fresh(Observation<'b>),
    /// The sensor delivered an old observation again (its timestamp did not advance).
    Stale,
    /// No observation arrived in time.
    Missing,
}

/// What went wrong in a control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// [`Input::Missing`].
    FrameMissing,
    /// [`Input::Stale`].
    FrameStale,
    /// Wrong number of frames, a frame, state or environment state of the wrong size, or an
    /// action buffer of the wrong size (the runtime's `InputSize` error).
    BadShape(Error),
    /// Every byte of camera `camera`'s frame is the same value (a dead or covered camera).
    FrameBlank {
        /// The camera.
        camera: u8,
    },
    /// A state value is NaN or ±inf.
    NonFinite {
        /// "state" or "environment state".
        what: &'static str,
        /// Its index.
        index: u32,
    },
    /// A state value is outside the training range by more than the margin.
    OutOfRange {
        /// "state" or "environment state".
        what: &'static str,
        /// Its index.
        index: u32,
    },
    /// The step took longer than the deadline.
    Overrun {
        /// Microseconds it took.
        us: u32,
    },
    /// The policy produced a NaN or infinite action.
    NonFiniteAction,
    /// The policy returned an error.
    Policy(Error),
    /// The integrity re-check found changed bytes (latched).
    Integrity(Error),
}

/// Where the action of a step came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The policy, on this step's observation.
    Policy,
    /// The policy, on the last valid observation again.
    Repeated,
    /// The last action sent, again.
    Hold,
    /// The configured safe action.
    Safe,
    /// Nothing: no action was written (no action sent yet and no safe action configured).
    None,
}

/// The outcome of one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// Where `action` came from.
    pub source: Source,
    /// The step's fault, if any (the first one found).
    pub fault: Option<Fault>,
    /// Consecutive steps on a repeated observation, this one included.
    pub repeats: u32,
    /// Whether the action was clamped into the bounds.
    pub clamped: bool,
    /// What `select_action` did, when the policy ran.
    pub info: Option<StepInfo>,
}

/// What to send when the policy cannot be used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fallback {
    /// The last action sent (for an absolute-position action space: stay where commanded);
    /// the safe action, if configured, before any was sent.
    HoldLast,
    /// Always the configured safe action.
    Safe,
}

/// The guard's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct GuardConfig {
    /// Steps the last valid observation may stand in for a faulty one before the guard stops.
    pub max_repeats: u32,
    /// For MIN_MAX and quantile statistics: how far (in normalised units, where the training
    /// range is −1..1) a state may lie outside the range before it is refused.
    pub range_margin: f32,
    /// For MEAN_STD statistics: the largest |z| accepted.
    pub max_z: f32,
    /// Refuse frames whose bytes are all equal.
    pub reject_blank_frames: bool,
    /// Control-step deadline (microseconds, by the clock given to [`Guard::tick`]); `None`:
    /// no overrun check.
    pub deadline_us: Option<u64>,
    /// Consecutive overruns whose (late) actions are still sent.
    pub max_overruns: u32,
    /// What to send when the policy cannot be used.
    pub fallback: Fallback,
    /// The safe action (`action_dim` values, raw units), required by [`Fallback::Safe`].
    pub safe_action: Option<heapless::Vec<f32, MAX_VEC_DIM>>,
    /// Action bounds (lower, upper; `action_dim` values each) instead of the blob's.
    pub action_bounds: Option<(
        heapless::Vec<f32, MAX_VEC_DIM>,
        heapless::Vec<f32, MAX_VEC_DIM>,
    )>,
}

impl Default for GuardConfig {
    /// 3 repeats, margin 0.5, |z| ≤ 8, blank frames refused, no deadline, 1 overrun, hold the
    /// last action, the blob's bounds.
    fn default() -> Self {
        GuardConfig {
            max_repeats: 3,
            range_margin: 0.5,
            max_z: 8.0,
            reject_blank_frames: true,
            deadline_us: None,
            max_overruns: 1,
            fallback: Fallback::HoldLast,
            safe_action: None,
            action_bounds: None,
        }
    }
}

impl GuardConfig {
    /// The checks that cannot change a valid step's action: sizes, finiteness, the action
    /// bounds; no range check on the states, no blank-frame check, no deadline.
    pub fn pass_through() -> Self {
        GuardConfig {
            range_margin: f32::INFINITY,
            max_z: f32::INFINITY,
            reject_blank_frames: false,
            ..GuardConfig::default()
        }
    }
}

/// The action bounds a blob carries (see the module docs): `None` when it carries none.
pub fn blob_action_bounds(
    cfg: &ModelConfig,
    norm: &Norm,
) -> Option<([f32; MAX_VEC_DIM], [f32; MAX_VEC_DIM])> {
    let r = match (cfg.clip_sample, norm) {
        (Some(c), _) => c,
        (None, Norm::MinMax { .. } | Norm::Quantiles { .. } | Norm::Quantile10 { .. }) => 1.0,
        (None, Norm::MeanStd { .. } | Norm::Identity) => return None,
    };
    let (mut lo, mut hi) = ([0.0f32; MAX_VEC_DIM], [0.0f32; MAX_VEC_DIM]);
    for i in 0..(cfg.action_dim as usize).min(MAX_VEC_DIM) {
        let (a, b) = (unnormalize(norm, i, -r), unnormalize(norm, i, r));
        lo[i] = a.min(b);
        hi[i] = a.max(b);
    }
    Some((lo, hi))
}

/// A policy behind the guard: see the module docs. It borrows the policy (and, optionally, an
/// integrity scrubber of the policy's blob) for as long as it guards it.
pub struct Guard<'p, 'a, 't, const B: usize = MAX_BLOCKS> {
    policy: &'p mut Policy<'a, B>,
    cfg: GuardConfig,
    lo: [f32; MAX_VEC_DIM],
    hi: [f32; MAX_VEC_DIM],
    last: [f32; MAX_VEC_DIM],
    has_last: bool,
    repeats: u32,
    overruns: u32,
    /// The policy's queues hold observations older than the last valid one (it stopped, or
    /// it failed): reset it before the next valid observation.
    stopped: bool,
    latched: Option<Fault>,
    scrub: Option<&'p mut Scrubber<'t>>,
}

fn bad(field: &'static str, reason: &'static str) -> Error {
    Error::InvalidField { field, reason }
}

impl<'p, 'a, 't, const B: usize> Guard<'p, 'a, 't, B> {
    /// Puts `policy` behind a guard. `InvalidField` when the settings do not fit the policy
    /// (a safe action or bounds of another length, non-finite or inverted bounds, a safe action
    /// outside them, [`Fallback::Safe`] without a safe action, a blob without action bounds and
    /// none given, a non-finite margin).
    pub fn new(policy: &'p mut Policy<'a, B>, cfg: GuardConfig) -> Result<Self, Error> {
        let m = policy.config();
        let a = m.action_dim as usize;
        let (lo, hi) = match &cfg.action_bounds {
            Some((l, h)) => {
                if l.len() != a || h.len() != a {
                    return Err(bad("action_bounds", "one lower and one upper value per action dimension"));
                }
                let (mut lo, mut hi) = ([0.0f32; MAX_VEC_DIM], [0.0f32; MAX_VEC_DIM]);
                lo[..a].copy_from_slice(l);
                hi[..a].copy_from_slice(h);
                (lo, hi)
            }
            None => blob_action_bounds(m, &policy.header().norm.action).ok_or(bad(
                "action_bounds",
                "the blob carries none (no clip_sample, no min/max action statistics): give GuardConfig::action_bounds",
            ))?,
        };
        if (0..a).any(|i| !lo[i].is_finite() || !hi[i].is_finite() || lo[i] > hi[i]) {
            return Err(bad("action_bounds", "must be finite with lower ≤ upper"));
        }
        if let Some(s) = &cfg.safe_action {
            if s.len() != a {
                return Err(bad("safe_action", "one value per action dimension"));
            }
            if s.iter()
                .enumerate()
                .any(|(i, v)| !(lo[i] <= *v && *v <= hi[i]))
            {
                return Err(bad(
                    "safe_action",
                    "must be finite and inside the action bounds",
                ));
            }
        } else if cfg.fallback == Fallback::Safe {
            return Err(bad("safe_action", "Fallback::Safe needs a safe action"));
        }
        let neg = |m: f32| m.is_nan() || m < 0.0;
        if neg(cfg.range_margin) || neg(cfg.max_z) || cfg.max_z == 0.0 {
            return Err(bad(
                "range_margin",
                "margins must be non-negative (infinite: no check)",
            ));
        }
        Ok(Guard {
            policy,
            cfg,
            lo,
            hi,
            last: [0.0; MAX_VEC_DIM],
            has_last: false,
            repeats: 0,
            overruns: 0,
            stopped: false,
            latched: None,
            scrub: None,
        })
    }

    /// Re-checks the policy's blob ([`Policy::blob`]) with `scrubber` (built on the same
    /// bytes), one segment per [`Guard::tick`] ([`crate::integrity`]); a changed byte latches
    /// [`Fault::Integrity`].
    pub fn with_scrubber(mut self, scrubber: &'p mut Scrubber<'t>) -> Self {
        self.scrub = Some(scrubber);
        self
    }

    /// The policy (settings, config, plan).
    pub fn policy(&self) -> &Policy<'a, B> {
        self.policy
    }

    /// The policy, mutably (schedules, seeds).
    pub fn policy_mut(&mut self) -> &mut Policy<'a, B> {
        self.policy
    }

    /// The latched integrity fault, if the re-check found one.
    pub fn latched(&self) -> Option<Fault> {
        self.latched
    }

    /// The action bounds in use (`action_dim` values each).
    pub fn bounds(&self) -> (&[f32], &[f32]) {
        let a = self.policy.config().action_dim as usize;
        (&self.lo[..a], &self.hi[..a])
    }

    /// The integrity scrubber, when there is one.
    pub fn scrubber(&self) -> Option<&Scrubber<'t>> {
        self.scrub.as_deref()
    }

    /// Starts an episode: resets the policy and forgets the last action and every fault
    /// except a latched integrity fault.
    pub fn reset(&mut self) {
        self.policy.reset();
        self.has_last = false;
        self.repeats = 0;
        self.overruns = 0;
        self.stopped = false;
    }

    /// One control step: see the module docs. `action` (`action_dim` values) receives the
    /// action to send unless the verdict's source is [`Source::None`]; `noise` is passed to
    /// the policy as in [`Policy::select_action`].
    pub fn tick<C: Clock>(
        &mut self,
        input: Input<'_>,
        noise: Option<&[f32]>,
        action: &mut [f32],
        clock: &C,
    ) -> Verdict {
        let a = self.policy.config().action_dim as usize;
        let t0 = clock.now_us();
        if action.len() != a {
            return self.verdict(
                Source::None,
                Some(Fault::BadShape(Error::InputSize {
                    what: "action output",
                    expected: a as u32,
                    got: action.len().min(u32::MAX as usize) as u32,
                })),
                None,
                false,
            );
        }
        if let Some(s) = &mut self.scrub {
            if let Err(e) = s.tick(self.policy.blob()) {
                self.latched.get_or_insert(Fault::Integrity(e));
            }
        }
        if let Some(f) = self.latched {
            return self.fallback(action, f);
        }
        let fault = match &input {
            Input::Fresh(o) => self.check(o),
            Input::Stale => Some(Fault::FrameStale),
            Input::Missing => Some(Fault::FrameMissing),
        };
        let mut out = [0.0f32; MAX_VEC_DIM];
        let out = &mut out[..a];
        let (source, info, fault) = match (fault, input) {
            (None, Input::Fresh(o)) => {
                if self.stopped {
                    self.policy.reset();
                    self.stopped = false;
                }
                self.repeats = 0;
                match self.policy.select_action_timed(&o, noise, out, clock) {
                    Ok(info) => (Source::Policy, Some(info), None),
                    Err(e) => (Source::None, None, Some(Fault::Policy(e))),
                }
            }
            (Some(f), _) if !self.stopped && self.repeats < self.cfg.max_repeats => {
                match self.policy.select_action_repeat(noise, out, clock) {
                    Ok(info) => {
                        self.repeats += 1;
                        (Source::Repeated, Some(info), Some(f))
                    }
                    // nothing to repeat yet (the first step of an episode)
                    Err(_) => (Source::None, None, Some(f)),
                }
            }
            (f, _) => (Source::None, None, f),
        };
        if source == Source::None {
            // the policy did not run (stopped, nothing to repeat) or failed
            self.stopped = true;
            return self.fallback_with(action, fault, info);
        }
        if out.iter().any(|v| !v.is_finite()) {
            self.stopped = true;
            return self.fallback_with(action, Some(Fault::NonFiniteAction), info);
        }
        let mut fault = fault;
        if let Some(d) = self.cfg.deadline_us {
            let us = clock.now_us().saturating_sub(t0);
            if us > d {
                self.overruns += 1;
                let f = Fault::Overrun {
                    us: us.min(u32::MAX as u64) as u32,
                };
                fault.get_or_insert(f);
                if self.overruns > self.cfg.max_overruns {
                    return self.fallback_with(action, Some(f), info);
                }
            } else {
                self.overruns = 0;
            }
        }
        let clamped = self.send(out, action);
        self.verdict(source, fault, info, clamped)
    }

    /// Clamps `v` into the bounds, writes it to `action` and remembers it; whether it clamped.
    fn send(&mut self, v: &[f32], action: &mut [f32]) -> bool {
        let mut clamped = false;
        for (i, (o, &x)) in action.iter_mut().zip(v).enumerate() {
            let c = x.clamp(self.lo[i], self.hi[i]);
            clamped |= c != x;
            *o = c;
            self.last[i] = c;
        }
        self.has_last = true;
        clamped
    }

    fn fallback(&mut self, action: &mut [f32], f: Fault) -> Verdict {
        self.fallback_with(action, Some(f), None)
    }

    fn fallback_with(
        &mut self,
        action: &mut [f32],
        fault: Option<Fault>,
        info: Option<StepInfo>,
    ) -> Verdict {
        let a = action.len();
        let hold = self.cfg.fallback == Fallback::HoldLast && self.has_last;
        let source = if hold {
            let last = self.last;
            self.send(&last[..a], action);
            Source::Hold
        } else if let Some(s) = self.cfg.safe_action.clone() {
            self.send(&s, action);
            Source::Safe
        } else {
            Source::None
        };
        self.verdict(source, fault, info, false)
    }

    fn verdict(
        &self,
        source: Source,
        fault: Option<Fault>,
        info: Option<StepInfo>,
        clamped: bool,
    ) -> Verdict {
        Verdict {
            source,
            fault,
            repeats: if source == Source::Repeated {
                self.repeats
            } else {
                0
            },
            clamped,
            info,
        }
    }

    /// The first fault of an observation, if any: sizes and finiteness as `select_action`
    /// checks them ([`crate::policy::check_obs`]), then blank frames, then the ranges.
    fn check(&self, o: &Observation<'_>) -> Option<Fault> {
        match check_obs(self.policy.config(), self.policy.plan().frame_len, o) {
            Ok(()) => {}
            Err(Error::NonFiniteInput { what, index }) => {
                return Some(Fault::NonFinite { what, index })
            }
            Err(e) => return Some(Fault::BadShape(e)),
        }
        if self.cfg.reject_blank_frames {
            if let Some(c) = o
                .images
                .iter()
                .position(|im| im.iter().all(|&b| b == im[0]))
            {
                return Some(Fault::FrameBlank { camera: c as u8 });
            }
        }
        let norm = &self.policy.header().norm;
        self.range("state", &norm.state, o.state)
            .or_else(|| self.range("environment state", &norm.env_state, o.env_state))
    }

    /// The first value outside the training range by more than the margin (all are finite).
    fn range(&self, what: &'static str, n: &Norm, x: &[f32]) -> Option<Fault> {
        let lim = match n {
            Norm::Identity => return None,
            Norm::MeanStd { .. } => self.cfg.max_z,
            _ => 1.0 + self.cfg.range_margin,
        };
        x.iter()
            .enumerate()
            .find(|&(i, &v)| {
                let z = normalize(n, i, v).abs();
                z.is_nan() || z > lim
            })
            .map(|(i, _)| Fault::OutOfRange {
                what,
                index: i as u32,
            })
    }
}
