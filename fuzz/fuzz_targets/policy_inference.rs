//! Whole blob (fuzzed header, real weights, valid CRC so mutations reach the header checks) →
//! `Policy::new` → one `select_action` chunk. Never panics, whatever the header says.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::cell::RefCell;
use wrist_runtime::{Observation, Policy};

thread_local! {
    static BLOB: RefCell<Vec<u64>> = const { RefCell::new(Vec::new()) };
    static ARENA: RefCell<Vec<u64>> = const { RefCell::new(Vec::new()) };
}

/// Bigger arenas or frames than this are skipped (they are valid, just slow to fuzz).
const MAX_ARENA: usize = 64 << 20;
const MAX_FRAME: usize = 128 * 128 * 3;

fuzz_target!(|data: &[u8]| {
    let weights = wrist_fuzz::weights_of(wrist_fuzz::real_blob());
    BLOB.with(|b| {
        let mut b = b.borrow_mut();
        let n = wrist_fuzz::assemble(data, weights, &mut b);
        let bytes = &wrist_fuzz::as_bytes_mut(&mut b)[..n];
        let bytes: &[u8] = bytes;
        let Ok(need) = Policy::arena_bytes(bytes) else {
            return;
        };
        if need > MAX_ARENA {
            return;
        }
        ARENA.with(|a| {
            let mut a = a.borrow_mut();
            a.resize(need.div_ceil(8), 0);
            let arena = &mut wrist_fuzz::as_bytes_mut(&mut a)[..need];
            let Ok(mut p) = Policy::new(bytes, arena) else {
                return;
            };
            let cfg = p.config().clone();
            if cfg.image.frame_bytes() > MAX_FRAME || cfg.chunk_len() > 4096 {
                return;
            }
            let frame = vec![128u8; cfg.image.frame_bytes()];
            let state = vec![1.0f32; cfg.state_dim as usize];
            let mut act = vec![0.0f32; cfg.action_dim as usize];
            let r = p.select_action(
                &Observation {
                    images: &[&frame],
                    state: &state,
                    env_state: &[],
                },
                None,
                &mut act,
            );
            assert!(r.is_ok(), "a policy that loaded must run: {r:?}");
        });
    });
});
