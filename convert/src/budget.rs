//! `wrist plan`: the budget planner for a control rate. Measures (or reads) the per-op cost
//! table of a blob on the machine that will run it ([`wrist_runtime::Policy::measure_costs`]),
//! then asks the runtime's planner ([`wrist_runtime::schedule::plan_chunk_ahead`]) for the
//! work per control tick, the threshold and the slowest tick that fit the period.

use crate::{AlignedBytes, ConvertError as Error};
use serde::{Deserialize, Serialize};
use std::fmt::Write;
use wrist_runtime::arena::{plan_for, Pauses};
use wrist_runtime::platform::StdClock;
use wrist_runtime::schedule::{plan_chunk_ahead, Cost, OpCosts, TickPlan};
use wrist_runtime::{Observation, Policy, Work};

/// One measured cost, as stored in a cost file.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct CostJson {
    /// Fastest repetition, µs.
    pub min_us: u32,
    /// Slowest repetition, µs.
    pub max_us: u32,
}

/// One UNet op's cost with its name.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct OpJson {
    /// The op, as the memory plan names it (e.g. `unet mid.1 conv2+gn+mish`).
    pub op: String,
    /// Its multiply-accumulates.
    pub macs: u64,
    /// What it cost.
    pub cost: CostJson,
}

/// A cost table file (`wrist plan --save-costs`): what the planner needs, and where it was
/// measured.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct CostFile {
    /// CPU model / machine the figures come from.
    pub machine: String,
    /// Kernel path the runtime took.
    pub kernel_path: String,
    /// Kernel threads.
    pub threads: usize,
    /// Repetitions per figure.
    pub reps: u32,
    /// One encoder run.
    pub encoder: CostJson,
    /// A call that only pops an action.
    pub call_overhead: CostJson,
    /// Each UNet op in execution order (the DDIM update in the last).
    pub unet_ops: Vec<OpJson>,
}

fn to_json(c: Cost) -> CostJson {
    CostJson {
        min_us: c.min_us,
        max_us: c.max_us,
    }
}

fn from_json(c: CostJson) -> Cost {
    Cost {
        min_us: c.min_us,
        max_us: c.max_us,
    }
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Measures `blob`'s costs here (`reps` each, with the current kernel thread count): a
/// mid-grey frame and a zero state (and environment state) as the observation (the kernels' time does not depend on
/// the values).
pub fn measure(blob: &AlignedBytes, reps: u32, threads: usize) -> Result<CostFile, Error> {
    let need = Policy::arena_bytes_with(blob.as_slice(), Pauses::Ops)?;
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice())?;
    p.set_pauses(Pauses::Ops)?;
    let cfg = p.config().clone();
    let img = vec![128u8; cfg.image.frame_bytes()];
    let state = vec![0.0f32; cfg.state_dim as usize];
    let env_state = vec![0.0f32; cfg.env_state_dim as usize];
    // one frame per camera (none for an environment-state policy)
    let frames: Vec<&[u8]> = (0..cfg.n_cameras).map(|_| &img[..]).collect();
    let obs = Observation {
        images: &frames,
        state: &state,
        env_state: &env_state,
    };
    let mut c = OpCosts::default();
    p.measure_costs(&StdClock::default(), &obs, reps, &mut c)?;
    let plan = *p.plan();
    let g = wrist_runtime::arena::model_graph_for(&cfg, Pauses::Ops).graph;
    let unet_ops = (0..plan.unet_ops)
        .map(|k| OpJson {
            op: g.ops()[plan.unet_op0 + k].to_string(),
            macs: plan.unet_op_macs[k],
            cost: to_json(c.unet_op[k]),
        })
        .collect();
    Ok(CostFile {
        machine: cpu_model(),
        kernel_path: format!("{:?}", wrist_runtime::kernels::dispatch::path()),
        threads,
        reps,
        encoder: to_json(c.encoder),
        call_overhead: to_json(c.call_overhead),
        unet_ops,
    })
}

/// The runtime's table from a cost file.
pub fn op_costs(f: &CostFile) -> OpCosts {
    let mut c = OpCosts {
        encoder: from_json(f.encoder),
        call_overhead: from_json(f.call_overhead),
        unet_ops: f.unet_ops.len().min(wrist_runtime::planner::MAX_OPS),
        reps: f.reps,
        ..OpCosts::default()
    };
    for (k, o) in f.unet_ops.iter().take(c.unet_ops).enumerate() {
        c.unet_op[k] = from_json(o.cost);
    }
    c
}

/// Plans `blob` for `period_ms` with `budget_share` of it for computation; the report, and
/// the plan when one fits.
pub fn report(
    blob: &AlignedBytes,
    costs: &CostFile,
    period_ms: f64,
    budget_share: f64,
) -> Result<(String, Option<TickPlan>), Error> {
    let b = wrist_runtime::blob::Blob::parse(blob.as_slice())?;
    let cfg = &b.header.model;
    let steps = b.header.schedule.steps.len();
    let n_act = cfg.n_action_steps as usize;
    let plan = plan_for(cfg, Pauses::Ops);
    let c = op_costs(costs);
    let budget = (period_ms * 1000.0 * budget_share) as u64;
    let ms = |us: u64| us as f64 / 1000.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "costs: {} ({} path, {} thread(s)), slowest of {} reps: encoder {:.2} ms, UNet step {:.2} ms ({} ops), call {:.3} ms",
        costs.machine,
        costs.kernel_path,
        costs.threads,
        costs.reps,
        ms(c.encoder.max_us as u64),
        ms(c.step_max_us()),
        c.unet_ops,
        ms(c.call_overhead.max_us as u64)
    );
    let mut slow: Vec<&OpJson> = costs.unet_ops.iter().collect();
    slow.sort_by_key(|o| std::cmp::Reverse(o.cost.max_us));
    for o in slow.iter().take(3) {
        let _ = writeln!(
            s,
            "  slowest op: {:<34} {:>8.2} ms ({} MACs)",
            o.op,
            o.cost.max_us as f64 / 1000.0,
            o.macs
        );
    }
    let sync =
        c.encoder.max_us as u64 + c.call_overhead.max_us as u64 + c.step_max_us() * steps as u64;
    let _ = writeln!(
        s,
        "period {period_ms} ms, compute budget {:.2} ms per control step ({:.0} %); DDIM {steps} steps, {n_act} action steps",
        ms(budget),
        budget_share * 100.0
    );
    let _ = writeln!(
        s,
        "synchronous (look-ahead encoding): the chunk step takes {:.2} ms — {}",
        ms(sync),
        if sync <= budget {
            "fits"
        } else {
            "does not fit"
        }
    );
    match plan_chunk_ahead(&plan, steps, n_act, &c, budget) {
        Ok(t) => {
            let Work::Macs(m) = t.work else {
                unreachable!("the planner budgets in MACs")
            };
            let _ = writeln!(
                s,
                "chunk-ahead: UNet ops up to {m} MACs per control step (--macs-per-tick {m}); a chunk takes {} control steps; slowest control step {:.2} ms of the {:.2} ms budget",
                t.ready_after,
                ms(t.worst_call_us),
                ms(budget)
            );
            let _ = writeln!(
                s,
                "  threshold {}..={} (--threshold): {} begins a chunk as soon as the last is merged (actions {}–{} control steps old when executed); {} computes the fewest chunks (actions up to {} steps old)",
                t.threshold_min,
                t.threshold_max,
                t.threshold_max,
                t.ready_after,
                2 * t.ready_after - 1,
                t.threshold_min,
                n_act - 1
            );
            let _ = writeln!(
                s,
                "  arena {} bytes (the chunk pauses inside UNet steps)",
                plan.total_bytes
            );
            Ok((s, Some(t)))
        }
        Err(e) => {
            let _ = writeln!(s, "chunk-ahead: no schedule fits: {e}");
            Ok((s, None))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_file_round_trips_into_the_runtime_table() {
        let f = CostFile {
            machine: "m".into(),
            kernel_path: "Portable".into(),
            threads: 1,
            reps: 3,
            encoder: CostJson {
                min_us: 1,
                max_us: 2,
            },
            call_overhead: CostJson {
                min_us: 3,
                max_us: 4,
            },
            unet_ops: (0..5)
                .map(|k| OpJson {
                    op: format!("op{k}"),
                    macs: k,
                    cost: CostJson {
                        min_us: k as u32,
                        max_us: 10 * k as u32,
                    },
                })
                .collect(),
        };
        let back: CostFile = serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap();
        assert_eq!(back, f);
        let c = op_costs(&back);
        assert_eq!(c.unet_ops, 5);
        assert_eq!(c.step_max_us(), 100);
        assert_eq!(c.encoder.max_us, 2);
        assert_eq!(c.call_overhead.min_us, 3);
    }
}
