//! `--schedule` and its options: when the policy computes its chunks (synchronously, as LeRobot
//! computes them, or chunk-ahead), and a schedule in words.

use clap::ValueEnum;
use wrist_runtime::{Aggregate, ChunkAhead, Schedule, Work};

#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub enum ScheduleKind {
    /// LeRobot's select_action with look-ahead encoding: the whole chunk in the call whose
    /// action queue is empty, the frame before it encoded ahead (the same actions as
    /// `lerobot`, at most one encoder pass per call).
    #[value(alias = "look-ahead")]
    Sync,
    /// LeRobot's select_action exactly as LeRobot computes it: the chunk call re-encodes every
    /// queued frame (no feature cache, no look-ahead).
    Lerobot,
    /// LeRobot's async inference on this CPU: the next chunk begins when --threshold actions
    /// remain and runs --steps-per-tick DDIM steps per control step.
    ChunkAhead,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum AggregateKind {
    /// The new chunk's action.
    LatestOnly,
    /// 0.3·queued + 0.7·new (LeRobot's default).
    WeightedAverage,
    /// 0.5·queued + 0.5·new.
    Average,
    /// 0.7·queued + 0.3·new.
    Conservative,
}

impl From<AggregateKind> for Aggregate {
    fn from(k: AggregateKind) -> Aggregate {
        match k {
            AggregateKind::LatestOnly => Aggregate::LatestOnly,
            AggregateKind::WeightedAverage => Aggregate::Blend { old_weight: 0.3 },
            AggregateKind::Average => Aggregate::Blend { old_weight: 0.5 },
            AggregateKind::Conservative => Aggregate::Blend { old_weight: 0.7 },
        }
    }
}

/// When the policy computes its chunks.
#[derive(clap::Args, Clone)]
pub struct ScheduleArgs {
    /// Schedule.
    #[arg(long, value_enum, default_value_t = ScheduleKind::Sync)]
    pub schedule: ScheduleKind,
    /// chunk-ahead: queued actions at or below which the next chunk begins.
    #[arg(long, default_value_t = 4)]
    pub threshold: usize,
    /// chunk-ahead: DDIM steps per control step.
    #[arg(long, default_value_t = 3)]
    pub steps_per_tick: usize,
    /// chunk-ahead: instead of whole steps, UNet ops up to this many multiply-accumulates per
    /// control step (a step may be spread over several; the arena grows to keep what a pause
    /// inside a step holds).
    #[arg(long, conflicts_with = "steps_per_tick")]
    pub macs_per_tick: Option<u64>,
    /// chunk-ahead: how a new chunk's actions combine with the queued ones.
    #[arg(long, value_enum, default_value_t = AggregateKind::WeightedAverage)]
    pub aggregate: AggregateKind,
}

pub fn schedule_of(
    kind: ScheduleKind,
    threshold: usize,
    steps: usize,
    macs: Option<u64>,
    agg: AggregateKind,
) -> Schedule {
    match kind {
        ScheduleKind::Sync | ScheduleKind::Lerobot => Schedule::Synchronous,
        ScheduleKind::ChunkAhead => Schedule::ChunkAhead(ChunkAhead {
            threshold,
            work_per_tick: match macs {
                Some(m) => Work::Macs(m),
                None => Work::Steps(steps),
            },
            aggregate: agg.into(),
        }),
    }
}

impl ScheduleArgs {
    pub fn schedule(&self) -> Schedule {
        schedule_of(
            self.schedule,
            self.threshold,
            self.steps_per_tick,
            self.macs_per_tick,
            self.aggregate,
        )
    }
}

/// A schedule in words.
pub fn describe(s: Schedule, kind: ScheduleKind) -> String {
    match s {
        Schedule::Synchronous if kind == ScheduleKind::Lerobot => {
            "synchronous, every queued frame re-encoded in the chunk step (LeRobot's computation)"
                .into()
        }
        Schedule::Synchronous => {
            "synchronous with look-ahead encoding (LeRobot's select_action actions)".into()
        }
        Schedule::ChunkAhead(c) => format!(
            "chunk-ahead (threshold {}, {} per control step, {:?})",
            c.threshold,
            match c.work_per_tick {
                Work::Steps(n) => format!("{n} DDIM steps"),
                Work::Macs(m) => format!("UNet ops up to {m} MACs"),
            },
            c.aggregate
        ),
    }
}
