//! Zero heap allocations during `select_action`, `predict_chunk` and `begin_chunk` /
//! `advance_chunk`, on one thread and on two (`kernels::set_threads`): a counting global
//! allocator (firmware-sim's `CountingAlloc`) in this test binary (one test per binary, so no other thread allocates meanwhile).

use firmware_sim::device::{count_allocations, CountingAlloc};
use wrist_convert::AlignedBytes;
use wrist_runtime::{Observation, Policy};

// the device loop's counting allocator (firmware-sim), installed for this test binary
#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// One `select_action` per frame (the state from the frame's index; `noise` on every third
/// call when given, else the generator's); the chunks finished.
fn drive(p: &mut Policy<'_>, frames: &[Vec<u8>], noise: Option<&[f32]>) -> usize {
    let mut act = [0.0f32; 2];
    let mut chunks = 0;
    for (s, f) in frames.iter().enumerate() {
        let state = [s as f32 * 10.0, 200.0];
        let info = p
            .select_action(
                &Observation {
                    images: &[f],
                    state: &state,
                    env_state: &[],
                },
                noise.filter(|_| s % 3 == 0),
                &mut act,
            )
            .unwrap();
        chunks += info.chunk_computed as usize;
    }
    chunks
}

#[test]
fn select_action_allocates_nothing() {
    let (_tmp, blob) = wrist_tests::tiny_checkpoint().unwrap();
    let blob = AlignedBytes::from_slice(&blob);
    let need = Policy::arena_bytes(blob.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let frames: Vec<Vec<u8>> = (0..20)
        .map(|s| vec![(s * 11) as u8; cfg.image.frame_bytes()])
        .collect();
    let noise = vec![0.25f32; cfg.chunk_len()];
    let mut chunk = vec![0.0f32; cfg.chunk_len()];
    let w = [
        Observation {
            images: &[&frames[0]],
            state: &[1.0, 2.0],
            env_state: &[],
        },
        Observation {
            images: &[&frames[1]],
            state: &[3.0, 4.0],
            env_state: &[],
        },
    ];
    let mut allocs = 0;
    let (chunks, n) = count_allocations(|| {
        let chunks = drive(&mut p, &frames, Some(&noise));
        p.predict_chunk(&w, &noise, &mut chunk).unwrap();
        // a chunk denoised piecewise
        p.begin_chunk(&w, &noise).unwrap();
        while !p.advance_chunk(1).unwrap().is_ready() {}
        p.reset();
        chunks
    });
    allocs += n;
    // on two threads (the pool is created, with its threads, before control starts)
    assert_eq!(wrist_runtime::kernels::set_threads(2), 2);
    allocs += count_allocations(|| {
        p.predict_chunk(&w, &noise, &mut chunk).unwrap();
        drive(&mut p, &frames, None);
    })
    .1;
    wrist_runtime::kernels::set_threads(1);
    // chunk-ahead pausing inside UNet steps, piecewise by MACs, and measuring costs
    use wrist_runtime::{Aggregate, ChunkAhead, Schedule, Work};
    let sched = Schedule::ChunkAhead(ChunkAhead {
        threshold: 6,
        work_per_tick: Work::Macs(20_000),
        aggregate: Aggregate::Blend { old_weight: 0.3 },
    });
    let mut arena2 =
        AlignedBytes::zeroed(Policy::arena_bytes_for(blob.as_slice(), &sched).unwrap());
    let mut q = Policy::new(blob.as_slice(), arena2.as_mut_slice()).unwrap();
    q.set_schedule(sched).unwrap();
    let mut costs = wrist_runtime::schedule::OpCosts::default();
    let (ahead, n) = count_allocations(|| {
        let ahead = drive(&mut q, &frames, None);
        q.set_schedule(Schedule::Synchronous).unwrap();
        q.begin_chunk(&w, &noise).unwrap();
        while !q.advance_chunk_by(Work::Macs(5_000)).unwrap().is_ready() {}
        q.measure_costs(&wrist_runtime::platform::NoClock, &w[0], 2, &mut costs)
            .unwrap();
        ahead
    });
    allocs += n;
    assert!(ahead >= 4, "{ahead} chunks ahead");
    assert_eq!(costs.unet_ops, q.plan().unet_ops);
    assert_eq!(chunks, 3);
    assert_eq!(allocs, 0, "heap allocations during control");
}
