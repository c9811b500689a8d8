//! The guard in front of a real (tiny) policy, driven by a fuzzed sequence of control steps:
//! valid observations, missing and stale ones, blank and short frames, NaN, infinite and huge
//! states, action buffers of the wrong size, overruns (a clock that jumps), resets, under fuzzed
//! settings (repeats, overruns, fallback, safe action, explicit bounds). Never panics; every
//! action written is finite and inside the guard's bounds; a verdict without an action leaves
//! the buffer untouched.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::cell::{Cell, RefCell};
use wrist_runtime::guard::{Fallback, Guard, GuardConfig, Input, Source};
use wrist_runtime::platform::Clock;
use wrist_runtime::{Observation, Policy};

thread_local! {
    static POLICY: RefCell<Option<Policy<'static>>> = const { RefCell::new(None) };
}

/// A clock that jumps by a fuzzed amount at every read.
struct Jumpy<'d> {
    t: Cell<u64>,
    jumps: &'d [u8],
    i: Cell<usize>,
}
impl Clock for Jumpy<'_> {
    fn now_us(&self) -> u64 {
        let j = self
            .jumps
            .get(self.i.get() % self.jumps.len().max(1))
            .copied()
            .unwrap_or(0);
        self.i.set(self.i.get() + 1);
        self.t.set(self.t.get() + (j as u64) * 2_000);
        self.t.get()
    }
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    POLICY.with(|cell| {
        let mut cell = cell.borrow_mut();
        let p = cell.get_or_insert_with(|| {
            let blob = wrist_fuzz::leaked_copy(wrist_fuzz::real_blob());
            let need = Policy::arena_bytes(blob).expect("real blob");
            let arena = wrist_fuzz::leaked_zeroed(need);
            Policy::new(blob, arena).expect("real blob loads")
        });
        p.reset();
        let m = p.config().clone();
        let a_dim = m.action_dim as usize;
        let (s0, s1, s2, s3) = (data[0], data[1], data[2], data[3]);
        let ops = &data[4..];
        // the blob's bounds, to place a safe action and explicit bounds inside them
        let (lo, hi) = {
            let g = Guard::new(p, GuardConfig::default()).expect("the blob carries bounds");
            let (l, h) = g.bounds();
            (l.to_vec(), h.to_vec())
        };
        let mid: heapless::Vec<f32, 32> = lo.iter().zip(&hi).map(|(l, h)| 0.5 * (l + h)).collect();
        let tight = |f: f32| -> heapless::Vec<f32, 32> {
            lo.iter().zip(&hi).map(|(l, h)| l + f * (h - l)).collect()
        };
        let cfg = GuardConfig {
            max_repeats: (s0 % 6) as u32,
            max_overruns: (s1 % 4) as u32,
            deadline_us: (s1 & 0x80 != 0).then_some(10_000),
            fallback: if s2 & 1 == 0 {
                Fallback::HoldLast
            } else {
                Fallback::Safe
            },
            safe_action: (s2 & 3 != 0).then(|| mid.clone()),
            action_bounds: (s3 & 1 != 0).then(|| (tight(0.3), tight(0.7))),
            range_margin: (s3 >> 1) as f32 / 16.0,
            reject_blank_frames: s3 & 0x80 == 0,
            ..GuardConfig::default()
        };
        let mut g = match Guard::new(p, cfg) {
            Ok(g) => g,
            Err(_) => return,
        };
        let (lo, hi) = {
            let (l, h) = g.bounds();
            (l.to_vec(), h.to_vec())
        };
        let clock = Jumpy {
            t: Cell::new(0),
            jumps: ops,
            i: Cell::new(0),
        };
        let fl = m.image.frame_bytes();
        let mut frame = vec![0u8; fl];
        let mut state = vec![0.0f32; m.state_dim as usize];
        let mut env = vec![0.0f32; m.env_state_dim as usize];
        for (k, op) in ops.chunks(2).take(64).enumerate() {
            let (o, arg) = (op[0], op.get(1).copied().unwrap_or(0));
            for (i, b) in frame.iter_mut().enumerate() {
                *b = (i as u32)
                    .wrapping_mul(31)
                    .wrapping_add(k as u32 * 17 + arg as u32) as u8;
            }
            for (i, s) in state.iter_mut().enumerate() {
                *s = 100.0 + 10.0 * k as f32 + i as f32;
            }
            env.iter_mut().for_each(|e| *e = 200.0);
            let si = arg as usize % state.len().max(1);
            match o % 12 {
                3 => frame.fill(arg),
                5 if !state.is_empty() => state[si] = f32::NAN,
                6 if !state.is_empty() => state[si] = f32::INFINITY,
                7 if !state.is_empty() => state[si] = (arg as f32 - 128.0) * 1e4,
                8 => {
                    g.reset();
                    continue;
                }
                _ => {}
            }
            let short = if o % 12 == 4 {
                &frame[..(arg as usize) % fl]
            } else {
                &frame[..]
            };
            let frames: Vec<&[u8]> = (0..m.n_cameras).map(|_| short).collect();
            let input = match o % 12 {
                1 => Input::Missing,
                2 => Input::Stale,
                _ => Input::Fresh(Observation {
                    images: &frames,
                    state: &state,
                    env_state: &env,
                }),
            };
            let n = if o % 12 == 9 {
                (arg as usize) % 5
            } else {
                a_dim
            };
            let mut act = vec![f32::from_bits(0x7fc0_0bad); n];
            let v = g.tick(input, None, &mut act, &clock);
            if v.source == Source::None {
                assert!(
                    act.iter().all(|a| a.to_bits() == 0x7fc0_0bad),
                    "no action, buffer untouched"
                );
            } else {
                assert_eq!(n, a_dim);
                for (i, a) in act.iter().enumerate() {
                    assert!(
                        a.is_finite() && lo[i] <= *a && *a <= hi[i],
                        "{a} outside [{}, {}]",
                        lo[i],
                        hi[i]
                    );
                }
            }
        }
    });
});
