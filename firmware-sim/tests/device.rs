//! The device loop: zero heap allocations during control (counting allocator installed in this
//! test binary), honest deadline accounting, determinism, and the scripted mover.

use firmware_sim::device::{self, count_allocations, CountingAlloc, Driver, LoopConfig};
use wrist_convert::{convert_dir, wgen, AlignedBytes, ConvertOptions};
use wrist_runtime::Policy;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

fn tiny_blob() -> Vec<u8> {
    let tmp = tempfile::tempdir().unwrap();
    wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3).unwrap();
    convert_dir(
        tmp.path(),
        &ConvertOptions {
            ddim_steps: Some(4),
            ..Default::default()
        },
    )
    .unwrap()
    .blob
}

/// The allocation counter counts every thread while armed: the tests of this file run one at a
/// time so that one test's allocations are not counted in another's control loop.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn cfg(steps: u32, deadline_us: u64) -> LoopConfig {
    LoopConfig {
        episodes: 1,
        seed: 7,
        deadline_us,
        max_steps: steps,
        record_first_episode: false,
        first_action_waits: false,
    }
}

#[test]
fn policy_loop_allocates_nothing_and_counts_misses() {
    let _serial = serial();
    // the counter does count (so the 0 below means something)
    let (_, n) = count_allocations(|| std::hint::black_box(vec![1u8; 100]));
    assert!(n >= 1);

    let blob = AlignedBytes::from_slice(&tiny_blob());
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(blob.as_slice()).unwrap());
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
    // 17 steps with 8 actions per chunk: chunks at steps 0, 8, 16
    let s = device::run(Driver::Policy(&mut p), &cfg(17, 1_000_000_000)).unwrap();
    assert_eq!(s.heap_allocations_during_control, 0);
    assert_eq!(s.latencies.chunk_us.len(), 3);
    assert_eq!(s.latencies.denoise_step_us.len(), 3 * 4);
    // the first chunk encodes one frame (the queue holds copies); the steps before the later
    // chunks (7, 15) encode their frame ahead, so those chunks encode one each
    assert_eq!(s.latencies.encoder_us.len(), 1 + (1 + 1) + (1 + 1));
    assert_eq!(s.deadline_misses, 0);
    // a 1 ms deadline: every chunk step and every look-ahead step misses (an encoder run alone
    // takes far longer), and the steps that only pop an action do not
    let s2 = device::run(Driver::Policy(&mut p), &cfg(17, 1_000)).unwrap();
    assert_eq!(s2.deadline_misses, 3 + 2);
    // same seed, same episode
    assert_eq!(s.episodes[0].coverage, s2.episodes[0].coverage);
    // the arm waiting for the first action: step 0 has no deadline and is reported apart
    let s3 = device::run(
        Driver::Policy(&mut p),
        &LoopConfig {
            first_action_waits: true,
            ..cfg(17, 1_000)
        },
    )
    .unwrap();
    assert_eq!(s3.deadline_misses, 2 + 2);
    assert_eq!((s3.control_steps, s3.deadline_steps), (17, 16));
    assert_eq!(s3.latencies.first_action_us.len(), 1);
    assert_eq!(s3.latencies.control_step_us.len(), 16);
    assert_eq!(s3.episodes[0].coverage, s2.episodes[0].coverage);
}

/// Chunk-ahead with a MAC budget in the device loop: the arena the schedule needs, 0 heap
/// allocations, and chunks finished ahead (one encoder pass every step).
#[test]
fn chunk_ahead_by_macs_in_the_loop() {
    let _serial = serial();
    use wrist_runtime::{Aggregate, ChunkAhead, Schedule, Work};
    let blob = AlignedBytes::from_slice(&tiny_blob());
    let sched = Schedule::ChunkAhead(ChunkAhead {
        threshold: 6,
        work_per_tick: Work::Macs(20_000),
        aggregate: Aggregate::LatestOnly,
    });
    let need = Policy::arena_bytes_for(blob.as_slice(), &sched).unwrap();
    assert!(need > Policy::arena_bytes(blob.as_slice()).unwrap());
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
    p.set_schedule(sched).unwrap();
    let s = device::run(Driver::Policy(&mut p), &cfg(40, 1_000_000_000)).unwrap();
    assert_eq!(s.heap_allocations_during_control, 0);
    assert_eq!(s.latencies.encoder_us.len(), 40);
    assert!(
        s.latencies.chunk_us.len() >= 5,
        "{}",
        s.latencies.chunk_us.len()
    );
    assert_eq!(s.arena_bytes, need);
}

#[test]
fn scripted_mover_is_deterministic_and_moves_the_block() {
    let _serial = serial();
    let c = LoopConfig {
        episodes: 2,
        seed: 3,
        deadline_us: 100_000,
        max_steps: 120,
        record_first_episode: true,
        first_action_waits: false,
    };
    let a = device::run(Driver::Scripted, &c).unwrap();
    let b = device::run(Driver::Scripted, &c).unwrap();
    assert_eq!(a.episodes.len(), 2);
    for (x, y) in a.episodes.iter().zip(&b.episodes) {
        assert_eq!(x.coverage, y.coverage);
    }
    assert_eq!(a.frames.len(), a.episodes[0].steps as usize);
    // the block is pushed: coverage changes over the episode
    let cov = &a.episodes[0].coverage;
    assert!(cov.iter().any(|&v| (v - cov[0]).abs() > 1e-3));
    let text = device::format_summary(&a, false);
    assert!(text.contains("heap allocations during control: 0"));
}

#[test]
fn percentiles() {
    let _serial = serial();
    let p = device::pcts(&[5, 1, 3, 2, 4]);
    assert_eq!((p.n, p.p50, p.p99, p.max), (5, 3, 5, 5));
    assert_eq!(device::pcts(&[]).n, 0);
}
