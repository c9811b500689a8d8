//! A real (tiny) policy driven by a fuzzed sequence of API calls: schedules with any
//! threshold, work per tick (whole steps or MAC budgets that pause inside UNet steps) and blend
//! weight, pause layouts, `select_action` with valid or non-finite inputs, piecewise chunks,
//! UNet steps and encoder runs in a pause, resets, cost measurement. Never panics; a call with
//! valid inputs succeeds; a refused call is a typed error of the kinds the API documents; the
//! progress and queue stay within their bounds.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::cell::RefCell;
use wrist_runtime::arena::Pauses;
use wrist_runtime::platform::NoClock;
use wrist_runtime::schedule::OpCosts;
use wrist_runtime::{Aggregate, ChunkAhead, Error, Observation, Policy, Schedule, Work};

thread_local! {
    static POLICY: RefCell<Option<Policy<'static>>> = const { RefCell::new(None) };
}

struct Bytes<'d>(&'d [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn u32(&mut self) -> Option<u32> {
        let mut v = 0u32;
        for _ in 0..4 {
            v = (v << 8) | self.u8()? as u32;
        }
        Some(v)
    }
}

fn with_policy(f: impl FnOnce(&mut Policy<'static>)) {
    POLICY.with(|cell| {
        let mut cell = cell.borrow_mut();
        let p = cell.get_or_insert_with(|| {
            let blob = wrist_fuzz::leaked_copy(wrist_fuzz::real_blob());
            let need = Policy::arena_bytes_with(blob, Pauses::Ops).expect("real blob");
            let arena = wrist_fuzz::leaked_zeroed(need);
            Policy::new(blob, arena).expect("real blob loads")
        });
        f(p)
    });
}

fn allowed(e: &Error) -> bool {
    matches!(
        e,
        Error::InvalidField { .. }
            | Error::NoChunkInProgress
            | Error::InputSize { .. }
            | Error::NonFiniteInput { .. }
            | Error::ArenaTooSmall { .. }
    )
}

fuzz_target!(|data: &[u8]| {
    with_policy(|p| {
        p.reset();
        p.set_schedule(Schedule::Synchronous).unwrap();
        p.set_pauses(Pauses::Steps).unwrap();
        let cfg = p.config().clone();
        let (fl, sd, n) = (
            cfg.image.frame_bytes(),
            cfg.state_dim as usize,
            cfg.chunk_len(),
        );
        let n_act = cfg.n_action_steps as usize;
        let steps = p.header().schedule.steps.len();
        let frames = [vec![0u8; fl], vec![255u8; fl], vec![77u8; fl]];
        let mut d = Bytes(data);
        let mut act = vec![0.0f32; cfg.action_dim as usize];
        let mut out = vec![0.0f32; n];
        let mut feat = vec![0.0f32; cfg.feature_dim()];
        for _ in 0..24 {
            let Some(op) = d.u8() else { break };
            let arg = d.u8().unwrap_or(0);
            let frame = &frames[arg as usize % 3];
            let bad_state = arg & 0x40 != 0;
            let state: Vec<f32> = (0..sd)
                .map(|i| {
                    if bad_state && i == 0 {
                        f32::NAN
                    } else {
                        100.0 + i as f32 * 7.0
                    }
                })
                .collect();
            let noise: Vec<f32> = (0..n)
                .map(|k| ((k as f32) * 0.37 + arg as f32).sin())
                .collect();
            let obs = Observation {
                images: &[frame],
                state: &state,
                env_state: &[],
            };
            let r: Result<(), Error> = match op % 11 {
                0 => {
                    let threshold = d.u8().unwrap_or(0) as usize % (n_act + 2);
                    let work = if arg & 1 == 0 {
                        Work::Steps(d.u8().unwrap_or(0) as usize % 6)
                    } else {
                        Work::Macs(d.u32().unwrap_or(0) as u64)
                    };
                    let aggregate = match arg & 6 {
                        0 => Aggregate::LatestOnly,
                        2 => Aggregate::Blend {
                            old_weight: f32::NAN,
                        },
                        _ => Aggregate::Blend {
                            old_weight: d.u8().unwrap_or(0) as f32 / 200.0,
                        },
                    };
                    p.set_schedule(Schedule::ChunkAhead(ChunkAhead {
                        threshold,
                        work_per_tick: work,
                        aggregate,
                    }))
                }
                1 => p.set_schedule(Schedule::Synchronous),
                2 => p.set_pauses(if arg & 1 == 0 {
                    Pauses::Steps
                } else {
                    Pauses::Ops
                }),
                3 => {
                    let nz = (arg & 0x80 != 0).then_some(&noise[..]);
                    let r = p.select_action(&obs, nz, &mut act).map(|_| ());
                    if !bad_state {
                        assert!(r.is_ok(), "valid select_action refused: {r:?}");
                        assert!(act.iter().all(|a| a.is_finite()), "{act:?}");
                    }
                    r
                }
                4 => p.begin_chunk(&[obs, obs], &noise),
                5 => {
                    let w = if arg & 1 == 0 {
                        Work::Steps(arg as usize >> 1)
                    } else {
                        Work::Macs(d.u32().unwrap_or(0) as u64)
                    };
                    p.advance_chunk_by(w).map(|_| ())
                }
                6 => p.unet_step(arg as usize % (steps + 1), &noise, &mut out),
                7 => p.encode_frame(frame, &mut feat),
                8 => {
                    p.reset();
                    Ok(())
                }
                9 => p.predict_chunk(&[obs, obs], &noise, &mut out),
                _ => {
                    let mut c = OpCosts::default();
                    p.measure_costs(&NoClock, &obs, (arg % 2) as u32, &mut c)
                }
            };
            if let Err(e) = r {
                assert!(allowed(&e), "unexpected error {e:?} for op {}", op % 11);
            }
            if let Some(pr) = p.chunk_progress() {
                assert!(pr.steps_done <= pr.steps_total, "{pr:?}");
                assert!(pr.ops_done < pr.ops_per_step.max(1), "{pr:?}");
            }
            assert!(p.queued_actions() <= n_act);
        }
    });
});
