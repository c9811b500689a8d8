//! The chunk-ahead schedule (`Schedule::ChunkAhead`) against an executable model of its
//! definition — LeRobot's async inference (a chunk begins on the observation window of the call
//! where the queue falls to the threshold; when ready, the actions for past calls are dropped
//! and the rest aggregated with the queued ones for the same calls) computed by the policy's own
//! calls, `work_per_tick` per call (whole DDIM steps, or UNet ops up to a MAC budget, which
//! pauses inside steps while every call encodes its frame in the same arena). The model takes every chunk from `predict_chunk`
//! of a second policy on the window and noise of the call the chunk began in, so the test also
//! shows each chunk-ahead chunk has the bits of an uninterrupted chunk on its inputs.

use std::collections::VecDeque;
use wrist_convert::AlignedBytes;
use wrist_runtime::normalize::unnormalize;
use wrist_runtime::schedule::{advance, Cursor};
use wrist_runtime::{Aggregate, ChunkAhead, Error, Observation, Policy, Schedule, Work};

fn frame(n: usize, t: usize) -> Vec<u8> {
    (0..n).map(|i| ((i * 7 + t * 29) % 253) as u8).collect()
}
fn state(t: usize) -> [f32; 2] {
    [150.0 + 3.0 * t as f32, 300.0 - 2.0 * t as f32]
}
fn noise(n: usize, t: usize) -> Vec<f32> {
    (0..n)
        .map(|k| ((k * 13 + t * 7) as f32 * 0.37).sin())
        .collect()
}

/// Runs `calls` calls of `select_action` under `ca` and checks every action bit for bit
/// against the model; returns the calls in which chunks began ahead and how many calls finished
/// a chunk because the queue ran out.
fn check(blob: &[u8], ca: ChunkAhead, calls: usize) -> (Vec<usize>, usize) {
    let sched = Schedule::ChunkAhead(ca);
    let need = Policy::arena_bytes_for(blob, &sched).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut arena_ref = AlignedBytes::zeroed(Policy::arena_bytes(blob).unwrap());
    let mut p = Policy::new(blob, arena.as_mut_slice()).unwrap();
    let mut reference = Policy::new(blob, arena_ref.as_mut_slice()).unwrap();
    p.set_schedule(sched).unwrap();
    let plan = *p.plan();
    let cfg = p.config().clone();
    let (n_obs, n_act, a) = (
        cfg.n_obs_steps as usize,
        cfg.n_action_steps as usize,
        cfg.action_dim as usize,
    );
    let steps = p.header().schedule.steps.len();
    let norm = p.header().norm.action.clone();
    let fl = cfg.image.frame_bytes();
    let frames: Vec<Vec<u8>> = (0..calls).map(|t| frame(fl, t)).collect();
    let sets: Vec<[&[u8]; 1]> = frames.iter().map(|f| [f.as_slice()]).collect();
    let states: Vec<[f32; 2]> = (0..calls).map(state).collect();
    let noises: Vec<Vec<f32>> = (0..calls).map(|t| noise(cfg.chunk_len(), t)).collect();
    // the chunk LeRobot computes on the window of call t (after a reset: copies of frame 0)
    let mut chunk_of = |t: usize| -> Vec<f32> {
        let w: Vec<Observation<'_>> = (0..n_obs)
            .map(|j| {
                let s = (t + j + 1).saturating_sub(n_obs);
                Observation {
                    images: &sets[s],
                    state: &states[s],
                    env_state: &[],
                }
            })
            .collect();
        let mut c = vec![0.0f32; cfg.chunk_len()];
        reference.predict_chunk(&w, &noises[t], &mut c).unwrap();
        c
    };
    let agg = |old: f32, new: f32| match ca.aggregate {
        Aggregate::LatestOnly => new,
        Aggregate::Blend { old_weight } => old_weight * old + (1.0 - old_weight) * new,
    };
    // the model: queued normalised actions (front = this call's), the chunk in progress
    let mut queue: VecDeque<Vec<f32>> = VecDeque::new();
    let mut job: Option<(usize, Cursor)> = None; // (call it began in, progress)
                                                 // steps run whole between two positions (what a call reports in step_us)
    let whole = |a: Cursor, b: Cursor| {
        (a.step..b.step)
            .filter(|&s| s > a.step || a.op == 0)
            .count()
    };
    let done_at = Cursor { step: steps, op: 0 };
    let (mut began, mut forced) = (Vec::new(), 0);
    let merge = |queue: &mut VecDeque<Vec<f32>>, t0: usize, now: usize, c: &[f32]| {
        let late = (now - t0).min(n_act);
        let merged: VecDeque<Vec<f32>> = (0..n_act - late)
            .map(|k| {
                let new = &c[(n_obs - 1 + late + k) * a..(n_obs - 1 + late + k + 1) * a];
                match queue.get(k) {
                    Some(old) => old.iter().zip(new).map(|(&o, &n)| agg(o, n)).collect(),
                    None => new.to_vec(),
                }
            })
            .collect();
        *queue = merged;
    };
    let mut act = [0.0f32; 2];
    for t in 0..calls {
        let info = p
            .select_action(
                &Observation {
                    images: &[&frames[t]],
                    state: &states[t],
                    env_state: &[],
                },
                Some(&noises[t]),
                &mut act,
            )
            .unwrap();
        // the model's call t
        let mut ready = false;
        let mut steps_run = 0;
        if let Some((t0, done)) = job {
            let d = advance(ca.work_per_tick, done, &plan, steps);
            steps_run += whole(done, d);
            if d.is_done(steps) {
                let c = chunk_of(t0);
                merge(&mut queue, t0, t, &c);
                job = None;
                ready = true;
            } else {
                job = Some((t0, d));
            }
        }
        if queue.is_empty() {
            if let Some((t0, done)) = job.take() {
                forced += 1;
                ready = true;
                steps_run += whole(done, done_at);
                let c = chunk_of(t0);
                merge(&mut queue, t0, t, &c);
            }
        }
        if queue.is_empty() {
            let c = chunk_of(t);
            steps_run += steps;
            queue = (0..n_act)
                .map(|k| c[(n_obs - 1 + k) * a..(n_obs + k) * a].to_vec())
                .collect();
            ready = true;
        }
        let front = queue.pop_front().unwrap();
        if job.is_none() && queue.len() <= ca.threshold {
            job = Some((t, Cursor::default()));
            began.push(t);
        }
        let want: Vec<u32> = front
            .iter()
            .enumerate()
            .map(|(i, &v)| unnormalize(&norm, i, v).to_bits())
            .collect();
        let got: Vec<u32> = act.iter().map(|v| v.to_bits()).collect();
        assert_eq!(got, want, "{ca:?}: action of call {t}");
        assert_eq!(p.queued_actions(), queue.len(), "{ca:?}: queue at call {t}");
        assert_eq!(
            info.step_us.len(),
            steps_run,
            "{ca:?}: DDIM steps in call {t}"
        );
        assert_eq!(
            info.chunk_computed, ready,
            "{ca:?}: chunk finished in call {t}"
        );
        // every call encodes its own frame, and no other (the first: copies of one frame)
        assert_eq!(info.frames_encoded, 1, "{ca:?}: encoder passes in call {t}");
    }
    (began, forced)
}

fn tiny_blob() -> AlignedBytes {
    AlignedBytes::from_slice(&wrist_tests::tiny_checkpoint().unwrap().1)
}

#[test]
fn chunk_ahead_follows_lerobot_async_semantics() {
    let b = tiny_blob();
    // 4 DDIM steps, 8 actions per chunk
    let steps = |n| Work::Steps(n);
    for (threshold, work_per_tick, aggregate) in [
        // ready before the queue runs out: every call runs at most its steps
        (4, steps(1), Aggregate::LatestOnly),
        (3, steps(1), Aggregate::LatestOnly),
        (7, steps(1), Aggregate::LatestOnly),
        (4, steps(1), Aggregate::Blend { old_weight: 0.3 }),
        (6, steps(2), Aggregate::Blend { old_weight: 0.7 }),
        // the queue runs out first: that call finishes the chunk
        (2, steps(1), Aggregate::LatestOnly),
        (1, steps(1), Aggregate::Blend { old_weight: 0.5 }),
    ] {
        let ca = ChunkAhead {
            threshold,
            work_per_tick,
            aggregate,
        };
        let (began, forced) = check(b.as_slice(), ca, 40);
        // the runtime's own statement of the rule agrees with what happened
        let plan = wrist_runtime::arena::plan(&tiny_config(b.as_slice()));
        assert_eq!(ca.ready_in_time(&plan, 4, 8), forced == 0, "{ca:?}");
        assert!(began.len() >= 4, "{ca:?}: chunks began in calls {began:?}");
        let Work::Steps(steps_per_tick) = work_per_tick else {
            unreachable!()
        };
        let r = 4usize.div_ceil(steps_per_tick);
        // in time (docs/runtime-api.md) iff r ≤ threshold + 1 and 2r ≤ n_action_steps
        if r <= threshold + 1 && 2 * r <= 8 {
            // ready in time; in steady state a chunk begins every max(r, n_act − 1 − threshold)
            // calls (docs/runtime-api.md)
            assert_eq!(forced, 0, "{ca:?}");
            let period = r.max(8 - 1 - threshold);
            for w in began[1..].windows(2) {
                assert_eq!(
                    w[1] - w[0],
                    period,
                    "{ca:?}: chunks began in calls {began:?}"
                );
            }
        } else {
            assert!(forced > 0, "{ca:?}");
        }
    }
}

fn tiny_config(blob: &[u8]) -> wrist_runtime::config::ModelConfig {
    wrist_runtime::blob::Blob::parse(blob).unwrap().header.model
}

/// A MAC budget per call pauses chunks inside UNet steps, while every call encodes its frame in
/// the same arena: the actions are still the model's (every chunk bit-identical to an
/// uninterrupted one), and the number of calls per chunk is the packing rule's.
#[test]
fn chunk_ahead_pauses_inside_unet_steps() {
    let b = tiny_blob();
    let cfg = tiny_config(b.as_slice());
    let plan = wrist_runtime::arena::plan_for(&cfg, wrist_runtime::arena::Pauses::Ops);
    let step: u64 = plan.unet_op_macs[..plan.unet_ops].iter().sum();
    // a third of a step, a step and a half, one op at a time (4 DDIM steps, 8 actions)
    for (threshold, macs, aggregate) in [
        (7, step / 3, Aggregate::Blend { old_weight: 0.3 }),
        (4, step + step / 2, Aggregate::LatestOnly),
        (3, 1, Aggregate::LatestOnly),
    ] {
        let ca = ChunkAhead {
            threshold,
            work_per_tick: Work::Macs(macs),
            aggregate,
        };
        let (began, forced) = check(b.as_slice(), ca, 40);
        let r = ca.ready_after(&plan, 4);
        assert!(r > 1);
        assert_eq!(
            ca.ready_in_time(&plan, 4, 8),
            forced == 0,
            "{ca:?} (r = {r})"
        );
        assert!(!began.is_empty(), "{ca:?}");
    }
}

/// The arena a pausing schedule needs is checked, and the plan grows only for it.
#[test]
fn pausing_inside_steps_needs_its_arena() {
    let b = tiny_blob();
    let ca = Schedule::ChunkAhead(ChunkAhead {
        threshold: 4,
        work_per_tick: Work::Macs(1000),
        aggregate: Aggregate::LatestOnly,
    });
    let small = Policy::arena_bytes(b.as_slice()).unwrap();
    let big = Policy::arena_bytes_for(b.as_slice(), &ca).unwrap();
    assert!(big > small, "{big} vs {small}");
    assert_eq!(
        Policy::arena_bytes_for(b.as_slice(), &Schedule::Synchronous).unwrap(),
        small
    );
    let mut arena = AlignedBytes::zeroed(small);
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    assert_eq!(
        p.set_schedule(ca),
        Err(Error::ArenaTooSmall {
            needed: big as u64,
            got: small as u64
        })
    );
    assert_eq!(p.schedule(), Schedule::Synchronous);
    assert_eq!(p.plan().total_bytes, small);
    // manual pauses inside a step need the layout too
    let fl = p.config().image.frame_bytes();
    let img = vec![7u8; fl];
    let imgs = [img.as_slice()];
    let st = [1.0f32, 2.0];
    let w = vec![
        Observation {
            images: &imgs,
            state: &st,
            env_state: &[]
        };
        2
    ];
    let nz = vec![0.1f32; p.config().chunk_len()];
    p.begin_chunk(&w, &nz).unwrap();
    assert!(matches!(
        p.advance_chunk_by(Work::Macs(1000)),
        Err(Error::InvalidField { field: "work", .. })
    ));
    let mut arena = AlignedBytes::zeroed(big);
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    p.set_schedule(ca).unwrap();
    assert_eq!(p.plan().total_bytes, big);
    assert!(matches!(
        p.set_pauses(wrist_runtime::arena::Pauses::Steps),
        Err(Error::InvalidField {
            field: "pauses",
            ..
        })
    ));
    p.set_schedule(Schedule::Synchronous).unwrap();
    p.set_pauses(wrist_runtime::arena::Pauses::Steps).unwrap();
    assert_eq!(p.plan().total_bytes, small);
}

#[test]
fn chunk_ahead_settings_are_checked() {
    let b = tiny_blob();
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let ok = ChunkAhead {
        threshold: 4,
        work_per_tick: Work::Steps(1),
        aggregate: Aggregate::LatestOnly,
    };
    for bad in [
        ChunkAhead { threshold: 0, ..ok },
        ChunkAhead { threshold: 8, ..ok },
        ChunkAhead {
            work_per_tick: Work::Steps(0),
            ..ok
        },
        ChunkAhead {
            work_per_tick: Work::Macs(0),
            ..ok
        },
        ChunkAhead {
            aggregate: Aggregate::Blend { old_weight: 1.5 },
            ..ok
        },
        ChunkAhead {
            aggregate: Aggregate::Blend {
                old_weight: f32::NAN,
            },
            ..ok
        },
    ] {
        assert!(
            matches!(
                p.set_schedule(Schedule::ChunkAhead(bad)),
                Err(Error::InvalidField { .. })
            ),
            "{bad:?}"
        );
        assert_eq!(p.schedule(), Schedule::Synchronous);
    }
    p.set_schedule(Schedule::ChunkAhead(ok)).unwrap();
    assert_eq!(p.schedule(), Schedule::ChunkAhead(ok));
    // the chunk-ahead schedule owns the chunk in progress
    let cfg = p.config().clone();
    let f = vec![0u8; cfg.image.frame_bytes()];
    let o = Observation {
        images: &[&f],
        state: &[1.0, 2.0],
        env_state: &[],
    };
    let w = vec![o; cfg.n_obs_steps as usize];
    let n = vec![0.0f32; cfg.chunk_len()];
    assert!(matches!(
        p.begin_chunk(&w, &n),
        Err(Error::InvalidField { .. })
    ));
    assert_eq!(p.advance_chunk(1), Err(Error::NoChunkInProgress));
}

/// `measure_costs` fills one cost per UNet op of the plan, refuses bad inputs with typed errors,
/// and leaves the policy reset: the next calls give the bits of a fresh policy's.
#[test]
fn measuring_costs_leaves_a_reset_policy() {
    use wrist_runtime::platform::Clock;
    use wrist_runtime::schedule::OpCosts;
    struct Ticks(std::cell::Cell<u64>);
    impl Clock for Ticks {
        fn now_us(&self) -> u64 {
            // every reading 3 µs after the last: each measured piece costs 3 µs
            self.0.set(self.0.get() + 3);
            self.0.get()
        }
    }
    let b = tiny_blob();
    let need = Policy::arena_bytes(b.as_slice()).unwrap();
    let (mut a1, mut a2) = (AlignedBytes::zeroed(need), AlignedBytes::zeroed(need));
    let mut p = Policy::new(b.as_slice(), a1.as_mut_slice()).unwrap();
    let mut fresh = Policy::new(b.as_slice(), a2.as_mut_slice()).unwrap();
    let fl = p.config().image.frame_bytes();
    let img = frame(fl, 3);
    let st = state(3);
    let o = Observation {
        images: &[&img],
        state: &st,
        env_state: &[],
    };
    let mut act = [0.0f32; 2];
    p.select_action(&o, Some(&noise(p.config().chunk_len(), 99)), &mut act)
        .unwrap();
    let mut c = OpCosts::default();
    let clock = Ticks(std::cell::Cell::new(0));
    assert!(matches!(
        p.measure_costs(&clock, &o, 0, &mut c),
        Err(Error::InvalidField { field: "reps", .. })
    ));
    let short = &img[..fl - 1];
    assert!(matches!(
        p.measure_costs(
            &clock,
            &Observation {
                images: &[short],
                state: &st,
                env_state: &[]
            },
            2,
            &mut c
        ),
        Err(Error::InputSize { what: "image", .. })
    ));
    p.measure_costs(&clock, &o, 3, &mut c).unwrap();
    assert_eq!(c.unet_ops, p.plan().unet_ops);
    assert_eq!(c.reps, 3);
    for k in 0..c.unet_ops {
        assert_eq!((c.unet_op[k].min_us, c.unet_op[k].max_us), (3, 3), "op {k}");
    }
    assert_eq!(c.encoder.max_us, 3);
    assert_eq!(p.queued_actions(), 0);
    for t in 0..12 {
        let img = frame(fl, t);
        let st = state(t);
        let o = Observation {
            images: &[&img],
            state: &st,
            env_state: &[],
        };
        let (mut x, mut y) = ([0.0f32; 2], [0.0f32; 2]);
        // the generator's noise: measuring did not advance it
        p.select_action(&o, None, &mut x).unwrap();
        fresh.select_action(&o, None, &mut y).unwrap();
        assert_eq!(x.map(f32::to_bits), y.map(f32::to_bits), "call {t}");
    }
}
