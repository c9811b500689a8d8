//! The chunk-ahead schedule (`Schedule::ChunkAhead`) against an executable model of its
//! definition — LeRobot's async inference (a chunk begins on the observation window of the call
//! where the queue falls to the threshold; when ready, the actions for past calls are dropped
//! and the rest aggregated with the queued ones for the same calls) computed by the policy's own
//! calls, `steps_per_tick` DDIM steps per call. The model takes every chunk from `predict_chunk`
//! of a second policy on the window and noise of the call the chunk began in, so the test also
//! shows each chunk-ahead chunk has the bits of an uninterrupted chunk on its inputs.

use std::collections::VecDeque;
use wrist_convert::AlignedBytes;
use wrist_runtime::normalize::unnormalize;
use wrist_runtime::{Aggregate, ChunkAhead, Error, Observation, Policy, Schedule};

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
    let need = Policy::arena_bytes(blob).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut arena_ref = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob, arena.as_mut_slice()).unwrap();
    let mut reference = Policy::new(blob, arena_ref.as_mut_slice()).unwrap();
    p.set_schedule(Schedule::ChunkAhead(ca)).unwrap();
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
    let states: Vec<[f32; 2]> = (0..calls).map(state).collect();
    let noises: Vec<Vec<f32>> = (0..calls).map(|t| noise(cfg.chunk_len(), t)).collect();
    // the chunk LeRobot computes on the window of call t (after a reset: copies of frame 0)
    let mut chunk_of = |t: usize| -> Vec<f32> {
        let w: Vec<Observation<'_>> = (0..n_obs)
            .map(|j| {
                let s = (t + j + 1).saturating_sub(n_obs);
                Observation {
                    image: &frames[s],
                    state: &states[s],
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
    let mut job: Option<(usize, usize)> = None; // (call it began in, steps done)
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
                    image: &frames[t],
                    state: &states[t],
                },
                Some(&noises[t]),
                &mut act,
            )
            .unwrap();
        // the model's call t
        let mut ready = false;
        let mut steps_run = 0;
        if let Some((t0, done)) = job {
            let d = (done + ca.steps_per_tick).min(steps);
            steps_run += d - done;
            if d == steps {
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
                steps_run += steps - done;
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
            job = Some((t, 0));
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
    for (threshold, steps_per_tick, aggregate) in [
        // ready before the queue runs out: every call runs at most its steps
        (4, 1, Aggregate::LatestOnly),
        (3, 1, Aggregate::LatestOnly),
        (7, 1, Aggregate::LatestOnly),
        (4, 1, Aggregate::Blend { old_weight: 0.3 }),
        (6, 2, Aggregate::Blend { old_weight: 0.7 }),
        // the queue runs out first: that call finishes the chunk
        (2, 1, Aggregate::LatestOnly),
        (1, 1, Aggregate::Blend { old_weight: 0.5 }),
    ] {
        let ca = ChunkAhead {
            threshold,
            steps_per_tick,
            aggregate,
        };
        let (began, forced) = check(b.as_slice(), ca, 40);
        // the runtime's own statement of the rule agrees with what happened
        assert_eq!(ca.ready_in_time(4, 8), forced == 0, "{ca:?}");
        assert!(began.len() >= 4, "{ca:?}: chunks began in calls {began:?}");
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

#[test]
fn chunk_ahead_settings_are_checked() {
    let b = tiny_blob();
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut p = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let ok = ChunkAhead {
        threshold: 4,
        steps_per_tick: 1,
        aggregate: Aggregate::LatestOnly,
    };
    for bad in [
        ChunkAhead { threshold: 0, ..ok },
        ChunkAhead { threshold: 8, ..ok },
        ChunkAhead {
            steps_per_tick: 0,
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
        image: &f,
        state: &[1.0, 2.0],
    };
    let w = vec![o; cfg.n_obs_steps as usize];
    let n = vec![0.0f32; cfg.chunk_len()];
    assert!(matches!(
        p.begin_chunk(&w, &n),
        Err(Error::InvalidField { .. })
    ));
    assert_eq!(p.advance_chunk(1), Err(Error::NoChunkInProgress));
}
