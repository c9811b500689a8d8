//! When chunks are computed: the synchronous schedule (LeRobot's `select_action`), the
//! chunk-ahead schedule (LeRobot's asynchronous inference on the policy's own CPU), how much of
//! a chunk one control tick advances ([`Work`]: DDIM steps, or multiply-accumulates of UNet ops
//! so that one step can be spread over several ticks), and the budget planner that picks the
//! work per tick and the threshold for a control period from costs measured on the target
//! ([`OpCosts`], [`plan_chunk_ahead`]).
//!
//! Everything here is arithmetic on the memory plan's op list ([`Plan::unet_op_macs`]): no
//! heap, no floats in the packing rule, the same answer on every target.
#![forbid(unsafe_code)]

use crate::arena::{Pauses, Plan};
use crate::planner::MAX_OPS;

/// When `select_action` computes chunks ([`crate::Policy::set_schedule`]).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Schedule {
    /// LeRobot's `select_action`: a whole chunk in the call whose action queue is empty (with
    /// look-ahead encoding when the feature cache is on: at most one encoder pass in that call).
    #[default]
    Synchronous,
    /// LeRobot's asynchronous inference, on the policy's own CPU: see [`ChunkAhead`].
    ChunkAhead(ChunkAhead),
}

impl Schedule {
    /// Where a chunk in progress pauses under this schedule: inside UNet steps for chunk-ahead
    /// with a [`Work::Macs`] budget (whose arena is [`Pauses::Ops`]'s), else between steps.
    pub fn pauses(&self) -> Pauses {
        match self {
            Schedule::ChunkAhead(ChunkAhead {
                work_per_tick: Work::Macs(_),
                ..
            }) => Pauses::Ops,
            _ => Pauses::Steps,
        }
    }
}

/// Chunk-ahead scheduling, LeRobot's async-inference semantics computed in the control loop's
/// own calls. Every call encodes its frame (one encoder pass). When, after a call's action is
/// popped, at most `threshold` actions remain and no chunk is in progress, a chunk begins on
/// the current observation window (that call's noise, or the generator's); each later call
/// advances it by `work_per_tick`. A chunk begun in call t holds the actions for calls
/// t, t+1, …, t+n_action_steps−1; when it is ready (in call t′), the actions for calls before
/// t′ are dropped and the rest merged with the queue ([`Aggregate`]) before call t′ pops its
/// action. If the queue runs empty first, the call that finds it empty finishes the chunk in
/// progress (or, with none, computes one synchronously): the only calls with more work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChunkAhead {
    /// Queued actions at or below which the next chunk begins (1 ≤ threshold < n_action_steps;
    /// LeRobot's `chunk_size_threshold` is this divided by n_action_steps).
    pub threshold: usize,
    /// How far each call advances the chunk in progress.
    pub work_per_tick: Work,
    /// How a ready chunk's actions combine with the queued ones for the same calls.
    pub aggregate: Aggregate,
}

impl ChunkAhead {
    /// Calls from a chunk's beginning to the call that finishes it, for `plan`'s UNet with
    /// `ddim_steps` steps ([`ticks_per_chunk`]).
    pub fn ready_after(&self, plan: &Plan, ddim_steps: usize) -> usize {
        ticks_per_chunk(self.work_per_tick, plan, ddim_steps)
    }

    /// Whether every chunk is ready before the action queue runs out (no call finishes one
    /// with more than its `work_per_tick`): r ≤ threshold + 1 and 2r ≤ n_action_steps, r from
    /// [`ChunkAhead::ready_after`] (a chunk finishing in its r-th call is merged before that
    /// call pops, and in steady state a chunk begins right after a merge with
    /// n_action_steps − r − 1 actions left).
    pub fn ready_in_time(&self, plan: &Plan, ddim_steps: usize, n_action_steps: usize) -> bool {
        let r = self.ready_after(plan, ddim_steps);
        r <= self.threshold + 1 && 2 * r <= n_action_steps
    }
}

/// How a new chunk's action combines with a queued action for the same call (LeRobot's
/// `aggregate_fn_name`); applied to normalised actions (the same as on raw ones in exact
/// arithmetic: the weights sum to 1 and the unnormalisation is affine).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aggregate {
    /// `latest_only`: the new action.
    LatestOnly,
    /// `old_weight`·old + (1 − old_weight)·new: LeRobot's `weighted_average` is 0.3, `average`
    /// 0.5, `conservative` 0.7.
    Blend {
        /// Weight of the queued action, in [0, 1].
        old_weight: f32,
    },
}

/// How much of a chunk in progress one call runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Work {
    /// Whole DDIM steps (≥ 1); a step left part-done by a [`Work::Macs`] call counts as one.
    Steps(usize),
    /// UNet ops in execution order while their multiply-accumulates ([`Plan::unet_op_macs`])
    /// add up to at most this many (≥ 1), and always at least one op: a step may be spread
    /// over several calls. Needs the [`Pauses::Ops`] arena.
    Macs(u64),
}

impl Work {
    /// Whether the amount is at least one.
    pub fn is_valid(&self) -> bool {
        match *self {
            Work::Steps(n) => n >= 1,
            Work::Macs(m) => m >= 1,
        }
    }
}

/// Where a chunk in progress stands: DDIM steps finished, and UNet ops of the next step done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cursor {
    /// DDIM steps finished (UNet call and DDIM update).
    pub step: usize,
    /// Ops of step `step`'s UNet call already run (0 ≤ op < [`Plan::unet_ops`]).
    pub op: usize,
}

impl Cursor {
    /// Whether all `steps_total` steps are finished.
    pub fn is_done(&self, steps_total: usize) -> bool {
        self.step >= steps_total
    }
}

/// Where one call with `work` leaves a chunk at `at` (of `steps_total` DDIM steps, on `plan`'s
/// UNet ops): the packing rule [`crate::Policy`] runs and the planner predicts with.
/// Always moves by at least one op unless the chunk is done.
pub fn advance(work: Work, at: Cursor, plan: &Plan, steps_total: usize) -> Cursor {
    let n_ops = plan.unet_ops.max(1);
    if at.is_done(steps_total) {
        return at;
    }
    match work {
        Work::Steps(n) => Cursor {
            step: at.step.saturating_add(n.max(1)).min(steps_total),
            op: 0,
        },
        Work::Macs(budget) => {
            let mut c = at;
            let mut spent = 0u64;
            loop {
                let m = plan.unet_op_macs[c.op];
                if spent > 0 && spent.saturating_add(m) > budget {
                    break;
                }
                spent = spent.saturating_add(m);
                c.op += 1;
                if c.op == n_ops {
                    c = Cursor {
                        step: c.step + 1,
                        op: 0,
                    };
                    if c.is_done(steps_total) {
                        break;
                    }
                }
            }
            c
        }
    }
}

/// Calls a chunk of `ddim_steps` steps takes with `work` per call.
pub fn ticks_per_chunk(work: Work, plan: &Plan, ddim_steps: usize) -> usize {
    let mut at = Cursor::default();
    let mut n = 0;
    while !at.is_done(ddim_steps) {
        at = advance(work, at, plan, ddim_steps);
        n += 1;
    }
    n
}

/// A cost in microseconds as measured: the fastest and the slowest of the repetitions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Cost {
    /// Fastest repetition.
    pub min_us: u32,
    /// Slowest repetition (what the planner budgets with).
    pub max_us: u32,
}

impl Cost {
    /// Folds one measurement in.
    pub fn add(&mut self, us: u32, first: bool) {
        if first {
            *self = Cost {
                min_us: us,
                max_us: us,
            };
        } else {
            self.min_us = self.min_us.min(us);
            self.max_us = self.max_us.max(us);
        }
    }
}

/// What each piece of a chunk-ahead tick costs on the target, measured by
/// [`crate::Policy::measure_costs`] with the target's clock (and thread count).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpCosts {
    /// One encoder run (the frame every chunk-ahead call encodes).
    pub encoder: Cost,
    /// Each UNet op, in execution order ([`Plan::unet_ops`] entries; the DDIM update is
    /// counted in the last op).
    pub unet_op: [Cost; MAX_OPS],
    /// Entries of `unet_op` in use.
    pub unet_ops: usize,
    /// The rest of a call: queue bookkeeping, (un)normalisation, merging a ready chunk.
    pub call_overhead: Cost,
    /// Repetitions behind each figure.
    pub reps: u32,
}

impl Default for OpCosts {
    fn default() -> Self {
        OpCosts {
            encoder: Cost::default(),
            unet_op: [Cost::default(); MAX_OPS],
            unet_ops: 0,
            call_overhead: Cost::default(),
            reps: 0,
        }
    }
}

impl OpCosts {
    /// Slowest time of one whole UNet step (µs).
    pub fn step_max_us(&self) -> u64 {
        self.unet_op[..self.unet_ops]
            .iter()
            .map(|c| c.max_us as u64)
            .sum()
    }
}

/// The budget planner's choice for a control period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickPlan {
    /// The work per call to configure ([`ChunkAhead::work_per_tick`]).
    pub work: Work,
    /// Calls a chunk takes with it (r).
    pub ready_after: usize,
    /// The smallest threshold that keeps every chunk in time (r − 1): fewest chunks.
    pub threshold_min: usize,
    /// The largest (n_action_steps − 1): a chunk always in progress, the freshest actions.
    pub threshold_max: usize,
    /// Predicted slowest call (µs): encoder + overhead + the slowest call's UNet ops, each at
    /// its slowest measured time.
    pub worst_call_us: u64,
    /// Predicted slowest call of the synchronous schedule, for comparison: one encoder run
    /// (look-ahead encoding) + the whole DDIM loop + overhead.
    pub synchronous_call_us: u64,
}

/// Why no chunk-ahead schedule fits a period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Infeasible {
    /// One encoder run and the call overhead alone take `us` of the `budget_us` a call may use.
    EncoderAlone {
        /// Encoder + overhead, µs.
        us: u64,
        /// Compute budget per call, µs.
        budget_us: u64,
    },
    /// The slowest UNet op (index `op`) does not fit beside the encoder: no pause point helps.
    OpTooLong {
        /// Index of the op in the UNet's execution order.
        op: usize,
        /// Its slowest time plus encoder and overhead, µs.
        us: u64,
        /// Compute budget per call, µs.
        budget_us: u64,
    },
    /// What fits in a call leaves a chunk needing `ticks` calls, more than the
    /// n_action_steps / 2 = `max_ticks` that keep every chunk in time.
    TooSlow {
        /// Calls a chunk needs at the largest work per call that fits.
        ticks: usize,
        /// Most calls allowed.
        max_ticks: usize,
    },
    /// The costs were measured on a different model (op counts differ), or the config has no
    /// action steps to spread a chunk over.
    Mismatch,
}

impl core::fmt::Display for Infeasible {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Infeasible::EncoderAlone { us, budget_us } => write!(
                f,
                "one encoder run and the call itself take {us} µs, the whole compute budget per call is {budget_us} µs"
            ),
            Infeasible::OpTooLong { op, us, budget_us } => write!(
                f,
                "UNet op {op} takes {us} µs with the encoder run beside it, more than the {budget_us} µs per call: no pause point helps (fewer threads busy elsewhere, a faster path or a longer period)"
            ),
            Infeasible::TooSlow { ticks, max_ticks } => write!(
                f,
                "what fits in a call leaves a chunk needing {ticks} calls, but only n_action_steps / 2 = {max_ticks} keep every chunk ready before the action queue runs out (more threads, fewer DDIM steps, or a longer period)"
            ),
            Infeasible::Mismatch => write!(
                f,
                "the costs were measured on another model (their op count differs from this plan's), or the policy has fewer than 2 action steps"
            ),
        }
    }
}

/// The most expensive call (µs of UNet work, by the ops' slowest times) and the number of
/// calls, when `work` is spent per call on a chunk of `ddim_steps` steps.
pub fn predict(work: Work, plan: &Plan, ddim_steps: usize, costs: &OpCosts) -> (u64, usize) {
    let n_ops = plan.unet_ops.max(1);
    let lin = |c: Cursor| c.step * n_ops + c.op;
    let mut at = Cursor::default();
    let (mut worst, mut n) = (0u64, 0usize);
    while !at.is_done(ddim_steps) {
        let next = advance(work, at, plan, ddim_steps);
        let us: u64 = (lin(at)..lin(next))
            .map(|k| costs.unet_op[k % n_ops].max_us as u64)
            .sum();
        worst = worst.max(us);
        n += 1;
        at = next;
    }
    (worst, n)
}

/// Picks the work per call for a chunk-ahead schedule with control period `period_us`, of which
/// `budget_us` may be computation (leave the rest to the rest of the control loop): among the
/// MAC budgets whose slowest call fits, the one that finishes a chunk in the fewest calls
/// (the freshest chunks), and of those the smallest (the most even load). `n_action_steps`
/// and `ddim_steps` from the blob; `plan` a [`Pauses::Ops`] plan; `costs` measured on the
/// target with the same thread count the loop will use.
pub fn plan_chunk_ahead(
    plan: &Plan,
    ddim_steps: usize,
    n_action_steps: usize,
    costs: &OpCosts,
    budget_us: u64,
) -> Result<TickPlan, Infeasible> {
    if costs.unet_ops != plan.unet_ops || plan.unet_ops == 0 || n_action_steps < 2 {
        return Err(Infeasible::Mismatch);
    }
    let fixed = costs.encoder.max_us as u64 + costs.call_overhead.max_us as u64;
    if fixed >= budget_us {
        return Err(Infeasible::EncoderAlone {
            us: fixed,
            budget_us,
        });
    }
    let room = budget_us - fixed;
    let ops = &costs.unet_op[..costs.unet_ops];
    let (slow_op, slow) = ops
        .iter()
        .enumerate()
        .max_by_key(|(_, c)| c.max_us)
        .map(|(i, c)| (i, c.max_us as u64))
        .unwrap_or((0, 0));
    if slow > room {
        return Err(Infeasible::OpTooLong {
            op: slow_op,
            us: fixed + slow,
            budget_us,
        });
    }
    let synchronous_call_us = fixed + costs.step_max_us() * ddim_steps as u64;
    let max_ticks = n_action_steps / 2;
    // Candidate budgets: the packing changes only where the budget crosses the MACs of a run
    // of consecutive ops, i.e. k whole steps plus a run of fewer than one step's ops.
    let step_macs: u64 = plan.unet_op_macs[..plan.unet_ops].iter().sum();
    let mut best: Option<(usize, u64, u64)> = None; // (ticks, macs, worst)
    let mut consider = |m: u64| {
        if m == 0 {
            return;
        }
        let (worst, n) = predict(Work::Macs(m), plan, ddim_steps, costs);
        if worst > room {
            return;
        }
        let better = match best {
            None => true,
            Some((bn, bm, _)) => n < bn || (n == bn && m < bm),
        };
        if better {
            best = Some((n, m, worst));
        }
    };
    for k in 0..ddim_steps as u64 {
        for i in 0..plan.unet_ops {
            let mut s = k * step_macs;
            for j in 0..plan.unet_ops {
                s += plan.unet_op_macs[(i + j) % plan.unet_ops];
                consider(s);
            }
        }
    }
    let (ticks, macs, worst) = match best {
        Some(b) => b,
        None => {
            return Err(Infeasible::OpTooLong {
                op: slow_op,
                us: fixed + slow,
                budget_us,
            })
        }
    };
    if ticks > max_ticks {
        return Err(Infeasible::TooSlow { ticks, max_ticks });
    }
    Ok(TickPlan {
        work: Work::Macs(macs),
        ready_after: ticks,
        threshold_min: ticks.saturating_sub(1).max(1),
        threshold_max: n_action_steps - 1,
        worst_call_us: fixed + worst,
        synchronous_call_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arena::plan_for;
    use crate::arena::tests::cfg;
    use crate::config::ModelConfig;

    fn small_config() -> ModelConfig {
        cfg(&[64, 128, 256], 96, 96, Some((84, 84)), 16)
    }

    #[test]
    fn packing_covers_every_op_once_and_respects_the_budget() {
        let cfg = small_config();
        let p = plan_for(&cfg, Pauses::Ops);
        let step: u64 = p.unet_op_macs[..p.unet_ops].iter().sum();
        for budget in [1, 1000, step / 7, step / 2, step, 3 * step] {
            let mut at = Cursor::default();
            let mut seen = 0usize;
            while !at.is_done(3) {
                let next = advance(Work::Macs(budget), at, &p, 3);
                let (a, b) = (
                    at.step * p.unet_ops + at.op,
                    next.step * p.unet_ops + next.op,
                );
                assert!(b > a, "no progress at {at:?}");
                let macs: u64 = (a..b).map(|k| p.unet_op_macs[k % p.unet_ops]).sum();
                // over the budget only by its first op that has MACs (zero-MAC ops come free)
                let nonzero = (a..b)
                    .filter(|&k| p.unet_op_macs[k % p.unet_ops] > 0)
                    .count();
                assert!(
                    macs <= budget || nonzero == 1,
                    "{budget}: {macs} in one call"
                );
                seen += b - a;
                at = next;
            }
            assert_eq!(seen, 3 * p.unet_ops);
        }
        assert_eq!(ticks_per_chunk(Work::Steps(2), &p, 5), 3);
        assert_eq!(ticks_per_chunk(Work::Macs(step), &p, 4), 4);
        // budget 1: one op with MACs per call, zero-MAC ops riding along with the next one;
        // the last op (the output transpose) has none, so it ends the chunk in a call alone
        let nonzero = p.unet_op_macs[..p.unet_ops]
            .iter()
            .filter(|&&m| m > 0)
            .count();
        assert_eq!(p.unet_op_macs[p.unet_ops - 1], 0);
        assert_eq!(ticks_per_chunk(Work::Macs(1), &p, 2), 2 * nonzero + 1);
    }

    /// Costs proportional to MACs (1 µs per `per_us` MACs) plus 50 µs per op.
    fn costs_like_macs(p: &Plan, enc: u32, per_us: u64) -> OpCosts {
        let mut c = OpCosts {
            encoder: Cost {
                min_us: enc,
                max_us: enc,
            },
            unet_ops: p.unet_ops,
            reps: 1,
            ..OpCosts::default()
        };
        for k in 0..p.unet_ops {
            let us = (p.unet_op_macs[k] / per_us) as u32 + 50;
            c.unet_op[k] = Cost {
                min_us: us,
                max_us: us,
            };
        }
        c
    }

    #[test]
    fn planner_finds_the_fewest_ticks_and_says_why_not() {
        let cfg = small_config();
        let p = plan_for(&cfg, Pauses::Ops);
        let step: u64 = p.unet_op_macs[..p.unet_ops].iter().sum();
        // ~5 ms per UNet step (10 GMAC/s + 50 µs per op), 10 steps; 10 ms encoder; 25 ms per call
        let c = costs_like_macs(&p, 10_000, 10_000);
        let budget = 25_000;
        let t = plan_chunk_ahead(&p, 10, 8, &c, budget).unwrap();
        assert!(t.worst_call_us <= budget, "{t:?}");
        let (w, r) = predict(t.work, &p, 10, &c);
        assert_eq!(r, t.ready_after);
        assert_eq!(w + 10_000, t.worst_call_us);
        assert_eq!(t.synchronous_call_us, 10_000 + 10 * c.step_max_us());
        assert!(t.ready_after > 1 && t.ready_after <= 4, "{t:?}");
        assert_eq!((t.threshold_min, t.threshold_max), (t.ready_after - 1, 7));
        // no MAC budget on a fine sweep does it in fewer calls within the budget
        for i in 1..=4000u64 {
            let m = i * 3 * step / 4000;
            let (w, r) = predict(Work::Macs(m), &p, 10, &c);
            assert!(
                w + 10_000 > budget || r >= t.ready_after,
                "{m} MACs: {r} calls, slowest {w} µs beats {t:?}"
            );
        }
        // encoder alone too slow
        assert!(matches!(
            plan_chunk_ahead(&p, 10, 8, &costs_like_macs(&p, 100_000, 10_000), 100_000),
            Err(Infeasible::EncoderAlone { .. })
        ));
        // one op longer than what is left
        let mut slow = costs_like_macs(&p, 10_000, 10_000);
        slow.unet_op[3].max_us = 95_000;
        assert_eq!(
            plan_chunk_ahead(&p, 10, 8, &slow, 100_000),
            Err(Infeasible::OpTooLong {
                op: 3,
                us: 105_000,
                budget_us: 100_000
            })
        );
        // everything fits but a chunk needs more than n_action_steps / 2 calls
        assert!(matches!(
            plan_chunk_ahead(&p, 10, 8, &costs_like_macs(&p, 10_000, 1_000), 15_000),
            Err(Infeasible::TooSlow { max_ticks: 4, .. })
        ));
        // costs of another model
        let mut other = costs_like_macs(&p, 10_000, 10_000);
        other.unet_ops -= 1;
        assert_eq!(
            plan_chunk_ahead(&p, 10, 8, &other, 100_000),
            Err(Infeasible::Mismatch)
        );
    }
}
