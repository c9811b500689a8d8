//! Faults at the arm, on the trained environment-state policy (`models/pusht-state`, f32) and a
//! small untrained image policy: the runtime's guard (each fault kind, its defined fallback,
//! bounds, finiteness), the integrity re-check (every region of the blob, every bit position
//! flipped between the ticks of a running policy is found within one cycle), and fault
//! injection in the device loop (no non-finite or out-of-bounds action reaches the simulator).

use firmware_sim::device::{self, CountingAlloc, Driver, FaultSetup, LoopConfig, Rig};
use firmware_sim::faults::FaultRates;
use firmware_sim::PushT;
use indicatif::ProgressBar;
use std::path::Path;
use std::sync::OnceLock;
use wrist_convert::{convert_dir, AlignedBytes, ConvertOptions};
use wrist_runtime::guard::{Fallback, Fault, Guard, GuardConfig, Input, Source};
use wrist_runtime::integrity::{table_len, Scrubber};
use wrist_runtime::platform::{Clock, NoClock};
use wrist_runtime::{Error, Observation, Policy};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// The allocation counter counts every thread while armed: every test of this file holds this
/// lock, so that no other test allocates while a loop counts.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn trained(weights: wrist_convert::quant::WeightType) -> &'static AlignedBytes {
    static F32: OnceLock<AlignedBytes> = OnceLock::new();
    static I8: OnceLock<AlignedBytes> = OnceLock::new();
    let cell = match weights {
        wrist_convert::quant::WeightType::I8 => &I8,
        _ => &F32,
    };
    cell.get_or_init(|| {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut o = ConvertOptions {
            weights,
            ..Default::default()
        };
        if weights == wrist_convert::quant::WeightType::I8 {
            o.calibrate = Some(
                wrist_convert::calibrate::read_calibration(
                    &repo.join("tests/fixtures/calib/pusht-state-demo128.safetensors"),
                )
                .unwrap(),
            );
        }
        AlignedBytes::from_slice(
            &convert_dir(&repo.join("models/pusht-state"), &o)
                .unwrap()
                .blob,
        )
    })
}

fn f32_blob() -> &'static [u8] {
    trained(wrist_convert::quant::WeightType::F32).as_slice()
}

/// A policy on `blob` in a leaked arena (tests only).
fn load(blob: &'static [u8]) -> Policy<'static> {
    let arena = Box::leak(Box::new(AlignedBytes::zeroed(
        Policy::arena_bytes(blob).unwrap(),
    )));
    Policy::new(blob, arena.as_mut_slice()).unwrap()
}

/// The observations of a short rollout of the scripted mover (states the policy sees in Push-T).
fn observations(n: usize) -> Vec<([f32; 2], [f32; 16])> {
    let mut env = PushT::new();
    env.reset(Some(100_000));
    (0..n)
        .map(|_| {
            let o = env.env_state_obs();
            let x = (
                o.agent_pos.map(|v| v as f32),
                o.environment_state.map(|v| v as f32),
            );
            let a = device::scripted_action(&env);
            env.step(a);
            x
        })
        .collect()
}

fn obs<'b>(s: &'b [f32; 2], e: &'b [f32; 16]) -> Observation<'b> {
    Observation {
        images: &[],
        state: s,
        env_state: e,
    }
}

fn guard_cfg() -> GuardConfig {
    GuardConfig::default()
}

#[test]
fn a_repeated_observation_is_the_last_valid_one_fed_again() {
    let _serial = serial();
    let o = observations(30);
    let mut p = load(f32_blob());
    let mut twin = load(f32_blob());
    p.set_seed(5);
    twin.set_seed(5);
    let mut g = Guard::new(&mut p, guard_cfg()).unwrap();
    let (mut a, mut b) = ([0.0f32; 2], [0.0f32; 2]);
    let mut last = 0;
    // faults at steps 3, 4 (missing, stale), 9 (NaN), 17 (far out of range)
    for (k, (s, e)) in o.iter().enumerate() {
        let mut s2 = *s;
        let input = match k {
            3 => Input::Missing,
            4 => Input::Stale,
            9 => {
                s2[1] = f32::NAN;
                Input::Fresh(obs(&s2, e))
            }
            17 => {
                s2[0] = 1e5;
                Input::Fresh(obs(&s2, e))
            }
            _ => Input::Fresh(obs(s, e)),
        };
        let v = g.tick(input, None, &mut a, &NoClock);
        let faulty = [3, 4, 9, 17].contains(&k);
        if !faulty {
            last = k;
        }
        // the twin gets the last valid observation explicitly
        let (ls, le) = &o[last];
        twin.select_action(&obs(ls, le), None, &mut b).unwrap();
        assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "step {k}");
        if faulty {
            assert_eq!(v.source, Source::Repeated, "step {k}");
        } else {
            assert_eq!((v.source, v.fault), (Source::Policy, None), "step {k}");
        }
        match k {
            3 => assert_eq!(v.fault, Some(Fault::FrameMissing)),
            4 => {
                assert_eq!(v.fault, Some(Fault::FrameStale));
                assert_eq!(v.repeats, 2);
            }
            9 => assert_eq!(
                v.fault,
                Some(Fault::NonFinite {
                    what: "state",
                    index: 1
                })
            ),
            17 => assert_eq!(
                v.fault,
                Some(Fault::OutOfRange {
                    what: "state",
                    index: 0
                })
            ),
            _ => {}
        }
    }
}

#[test]
fn after_max_repeats_the_guard_holds_then_resumes_from_a_reset_policy() {
    let _serial = serial();
    let o = observations(20);
    let mut p = load(f32_blob());
    let mut fresh = load(f32_blob());
    let cfg = GuardConfig {
        max_repeats: 2,
        ..guard_cfg()
    };
    let mut g = Guard::new(&mut p, cfg).unwrap();
    let mut a = [0.0f32; 2];
    for (s, e) in &o[..5] {
        assert_eq!(
            g.tick(Input::Fresh(obs(s, e)), None, &mut a, &NoClock)
                .source,
            Source::Policy
        );
    }
    let mut sent = a;
    let mut seq = Vec::new();
    for _ in 0..5 {
        let v = g.tick(Input::Missing, None, &mut a, &NoClock);
        seq.push(v.source);
        if v.source == Source::Hold {
            assert_eq!(a, sent, "a hold sends the last action sent again");
        }
        sent = a;
    }
    assert_eq!(
        seq,
        [
            Source::Repeated,
            Source::Repeated,
            Source::Hold,
            Source::Hold,
            Source::Hold
        ]
    );
    // the next valid observation: the policy starts again from empty queues, as after reset
    // (the same initial noise for both: the generator's draws so far differ)
    let (s, e) = &o[10];
    let noise: Vec<f32> = (0..32).map(|k| (0.37 * k as f32).sin()).collect();
    let v = g.tick(Input::Fresh(obs(s, e)), Some(&noise), &mut a, &NoClock);
    assert_eq!((v.source, v.fault), (Source::Policy, None));
    let mut b = [0.0f32; 2];
    fresh
        .select_action(&obs(s, e), Some(&noise), &mut b)
        .unwrap();
    assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
}

#[test]
fn nothing_to_repeat_or_hold_at_the_first_step() {
    let _serial = serial();
    let o = observations(2);
    let mut p = load(f32_blob());
    let mut a = [123.0f32; 2];
    {
        let mut g = Guard::new(&mut p, guard_cfg()).unwrap();
        let v = g.tick(Input::Missing, None, &mut a, &NoClock);
        assert_eq!(
            (v.source, v.fault),
            (Source::None, Some(Fault::FrameMissing))
        );
        assert_eq!(a, [123.0; 2], "no action written");
        let (s, e) = &o[0];
        assert_eq!(
            g.tick(Input::Fresh(obs(s, e)), None, &mut a, &NoClock)
                .source,
            Source::Policy
        );
    }
    // a configured safe action instead
    let safe: heapless::Vec<f32, 32> = heapless::Vec::from_slice(&[256.0, 256.0]).unwrap();
    let mut g = Guard::new(
        &mut p,
        GuardConfig {
            safe_action: Some(safe.clone()),
            ..guard_cfg()
        },
    )
    .unwrap();
    g.reset();
    let v = g.tick(Input::Stale, None, &mut a, &NoClock);
    assert_eq!(v.source, Source::Safe);
    assert_eq!(a, [256.0, 256.0]);
    // Fallback::Safe sends it whenever the policy cannot be used, even with a last action
    let mut g = Guard::new(
        &mut p,
        GuardConfig {
            safe_action: Some(safe),
            fallback: Fallback::Safe,
            max_repeats: 0,
            ..guard_cfg()
        },
    )
    .unwrap();
    g.reset();
    let (s, e) = &o[0];
    g.tick(Input::Fresh(obs(s, e)), None, &mut a, &NoClock);
    assert_ne!(a, [256.0, 256.0]);
    let v = g.tick(Input::Missing, None, &mut a, &NoClock);
    assert_eq!((v.source, a), (Source::Safe, [256.0, 256.0]));
}

#[test]
fn wrong_sizes_are_faults_not_errors() {
    let _serial = serial();
    let o = observations(3);
    let mut p = load(f32_blob());
    let mut g = Guard::new(&mut p, guard_cfg()).unwrap();
    let mut a = [0.0f32; 2];
    let (s, e) = &o[0];
    g.tick(Input::Fresh(obs(s, e)), None, &mut a, &NoClock);
    let short = [1.0f32; 15];
    let v = g.tick(
        Input::Fresh(Observation {
            images: &[],
            state: s,
            env_state: &short,
        }),
        None,
        &mut a,
        &NoClock,
    );
    assert_eq!(v.source, Source::Repeated);
    assert!(matches!(
        v.fault,
        Some(Fault::BadShape(Error::InputSize {
            what: "environment state",
            expected: 16,
            got: 15
        }))
    ));
    let frame = [0u8; 10];
    let v = g.tick(
        Input::Fresh(Observation {
            images: &[&frame],
            state: s,
            env_state: e,
        }),
        None,
        &mut a,
        &NoClock,
    );
    assert!(matches!(
        v.fault,
        Some(Fault::BadShape(Error::InputSize {
            what: "camera frames",
            ..
        }))
    ));
    // a wrong-size action buffer: nothing written, a typed fault
    let mut three = [7.0f32; 3];
    let v = g.tick(Input::Fresh(obs(s, e)), None, &mut three, &NoClock);
    assert_eq!(v.source, Source::None);
    assert_eq!(three, [7.0; 3]);
    // NaN in the environment state
    let mut e2 = *e;
    e2[11] = f32::INFINITY;
    let v = g.tick(Input::Fresh(obs(s, &e2)), None, &mut a, &NoClock);
    assert_eq!(
        v.fault,
        Some(Fault::NonFinite {
            what: "environment state",
            index: 11
        })
    );
    assert!(a.iter().all(|x| x.is_finite()));
}

/// A clock that advances `step` µs at every read.
struct Ticking(std::cell::Cell<u64>, u64);
impl Clock for Ticking {
    fn now_us(&self) -> u64 {
        self.0.set(self.0.get() + self.1);
        self.0.get()
    }
}

#[test]
fn overruns_are_flagged_then_held() {
    let _serial = serial();
    let o = observations(12);
    let mut p = load(f32_blob());
    let mut g = Guard::new(
        &mut p,
        GuardConfig {
            deadline_us: Some(100_000),
            max_overruns: 2,
            ..guard_cfg()
        },
    )
    .unwrap();
    let mut a = [0.0f32; 2];
    let slow = Ticking(Default::default(), 1_000_000);
    let fast = Ticking(Default::default(), 1);
    let (s, e) = &o[0];
    assert_eq!(
        g.tick(Input::Fresh(obs(s, e)), None, &mut a, &fast).fault,
        None
    );
    let held = a;
    let mut got = Vec::new();
    for (s, e) in &o[1..5] {
        let v = g.tick(Input::Fresh(obs(s, e)), None, &mut a, &slow);
        assert!(matches!(v.fault, Some(Fault::Overrun { us }) if us > 100_000));
        got.push(v.source);
    }
    // two late actions are still sent, then the last action is held
    assert_eq!(
        got,
        [Source::Policy, Source::Policy, Source::Hold, Source::Hold]
    );
    assert_ne!(a, held);
    let (s, e) = &o[5];
    let v = g.tick(Input::Fresh(obs(s, e)), None, &mut a, &fast);
    assert_eq!((v.source, v.fault), (Source::Policy, None), "on time again");
}

#[test]
fn actions_stay_inside_the_bounds() {
    let _serial = serial();
    let o = observations(40);
    let mut p = load(f32_blob());
    // the blob's bounds: the action statistics' range (clip_sample ±1 under MIN_MAX)
    let (lo, hi) = {
        let g = Guard::new(&mut p, guard_cfg()).unwrap();
        let (l, h) = g.bounds();
        (l.to_vec(), h.to_vec())
    };
    assert!(lo
        .iter()
        .zip(&hi)
        .all(|(l, h)| l < h && l.is_finite() && h.is_finite()));
    // tight explicit bounds clamp and say so
    let b = |v: f32| heapless::Vec::<f32, 32>::from_slice(&[v, v]).unwrap();
    let mut g = Guard::new(
        &mut p,
        GuardConfig {
            action_bounds: Some((b(250.0), b(260.0))),
            ..guard_cfg()
        },
    )
    .unwrap();
    g.reset();
    let mut a = [0.0f32; 2];
    let mut clamped = 0;
    for (s, e) in &o {
        let v = g.tick(Input::Fresh(obs(s, e)), None, &mut a, &NoClock);
        assert!(a.iter().all(|x| (250.0..=260.0).contains(x)), "{a:?}");
        clamped += v.clamped as u32;
    }
    assert!(clamped > 0);
    // settings that do not fit are refused
    for bad in [
        GuardConfig {
            action_bounds: Some((b(260.0), b(250.0))),
            ..guard_cfg()
        },
        GuardConfig {
            action_bounds: Some((heapless::Vec::from_slice(&[0.0]).unwrap(), b(1.0))),
            ..guard_cfg()
        },
        GuardConfig {
            safe_action: Some(b(1e6)),
            ..guard_cfg()
        },
        GuardConfig {
            fallback: Fallback::Safe,
            ..guard_cfg()
        },
        GuardConfig {
            range_margin: f32::NAN,
            ..guard_cfg()
        },
    ] {
        assert!(matches!(
            Guard::new(&mut p, bad),
            Err(Error::InvalidField { .. })
        ));
    }
}

#[test]
fn an_integrity_fault_latches_the_fallback() {
    let _serial = serial();
    let o = observations(12);
    let mut p = load(f32_blob());
    // a table made from other bytes stands for weights that changed after it was built
    let mut other = f32_blob().to_vec();
    let mid = other.len() / 2;
    other[mid] ^= 0x10;
    wrist_tests_fix_crc(&mut other);
    let seg = 1 << 20;
    let mut table = vec![0u32; table_len(other.len(), seg)];
    let mut s = Scrubber::new(&other, seg, &mut table).unwrap();
    let k = s.segments();
    let mut g = Guard::new(&mut p, guard_cfg())
        .unwrap()
        .with_scrubber(&mut s);
    let mut a = [0.0f32; 2];
    let mut first = None;
    for i in 0..k + 3 {
        let (st, e) = &o[i % o.len()];
        let v = g.tick(Input::Fresh(obs(st, e)), None, &mut a, &NoClock);
        if first.is_none() && matches!(v.fault, Some(Fault::Integrity(_))) {
            first = Some(i);
        }
        if let Some(f) = first {
            assert!(i >= f);
            assert!(matches!(
                v.fault,
                Some(Fault::Integrity(Error::WeightsCorrupted { .. }))
            ));
            assert_eq!(
                v.source,
                Source::Hold,
                "latched: the policy does not run again"
            );
        }
    }
    assert!(
        first.is_some_and(|f| f < k),
        "found within one cycle of {k} ticks"
    );
    assert!(matches!(
        g.latched(),
        Some(Fault::Integrity(Error::WeightsCorrupted { offset, .. })) if offset as usize <= mid && mid < offset as usize + seg
    ));
}

/// Recomputes the CRC of a (signed or unsigned) blob after an edit.
fn wrist_tests_fix_crc(b: &mut [u8]) {
    let fr = wrist_runtime::blob::framing(b).unwrap();
    let n = fr.signed_len;
    let c = wrist_runtime::crc::crc32(&b[..n - 4]);
    b[n - 4..n].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn every_flipped_bit_is_found_within_one_cycle() {
    let _serial = serial();
    // The calibrated i8 blob (4.5 MB): the policy runs on it while the re-check reads a mirror of
    // its bytes in which one bit is flipped at a time (Rust cannot soundly change bytes a live
    // `&[u8]` points to; the re-check reads the mirror exactly as it reads the policy's blob).
    let blob = trained(wrist_convert::quant::WeightType::I8).as_slice();
    let parsed = wrist_runtime::blob::Blob::parse(blob).unwrap();
    let fr = wrist_runtime::blob::framing(blob).unwrap();
    let signed = fr.signed_len;
    let seg = 64 << 10;
    let mut table = vec![0u32; table_len(signed, seg)];
    let mut s = Scrubber::new(blob, seg, &mut table).unwrap();
    let k = s.segments();
    assert_eq!(k, signed.div_ceil(seg));
    // offsets in every region: preamble, header, tensor table, padding before the weights,
    // the first, middle and last byte of a spread of tensors, the CRC
    let mut at: Vec<usize> = vec![0, 8, 12, 16, 31, 32, 33, fr.header_end - 1];
    if fr.weights_offset > fr.header_end {
        at.push(fr.header_end);
        at.push(fr.weights_offset - 1);
    }
    let tensors: Vec<_> = parsed.tensors().map(|t| t.unwrap()).collect();
    for t in tensors.iter().step_by((tensors.len() / 12).max(1)) {
        let o = fr.weights_offset + t.offset as usize;
        let n = t.len as usize;
        at.extend([o, o + n / 2, o + n - 1]);
    }
    at.extend([signed - 4, signed - 1]);
    let mut p = load(blob);
    let o = observations(8);
    let mut mirror = blob.to_vec();
    let mut act = [0.0f32; 2];
    let mut worst = 0;
    let mut n = 0;
    for &off in &at {
        for bit in 0..8 {
            mirror[off] ^= 1 << bit;
            let mut ticks = 0;
            loop {
                let (st, e) = &o[ticks % o.len()];
                p.select_action(&obs(st, e), None, &mut act).unwrap();
                ticks += 1;
                match s.tick(&mirror) {
                    Ok(_) => assert!(ticks <= k, "byte {off} bit {bit}: not found in {k} ticks"),
                    Err(Error::WeightsCorrupted { offset, len }) => {
                        assert!(offset as usize <= off && off < (offset + len as u64) as usize);
                        break;
                    }
                    Err(e) => panic!("{e}"),
                }
            }
            worst = worst.max(ticks);
            n += 1;
            mirror[off] ^= 1 << bit;
        }
    }
    assert!(worst <= k);
    assert_eq!(n, at.len() * 8);
    // restored: two whole cycles without a false alarm, and the whole check passes
    for _ in 0..2 * k {
        s.tick(&mirror).unwrap();
    }
    s.check_all(&mirror).unwrap();
    mirror[signed / 3] ^= 0x80;
    assert!(matches!(
        s.check_all(&mirror),
        Err(Error::WeightsCorrupted { .. })
    ));
    // a blob that no longer matches its own CRC cannot seed a table
    assert!(matches!(
        Scrubber::new(&mirror, seg, &mut table),
        Err(Error::Checksum { .. })
    ));
    assert!(matches!(
        Scrubber::new(blob, seg, &mut table[..k - 1]),
        Err(Error::InputSize { .. })
    ));
}

fn loop_cfg(episodes: usize) -> LoopConfig {
    LoopConfig {
        episodes,
        seed: 100_000,
        deadline_us: 100_000,
        max_steps: 300,
        record_first_episode: false,
        first_action_waits: false,
    }
}

fn setup(rates: FaultRates, scrub: usize) -> FaultSetup {
    FaultSetup {
        rates,
        guard: GuardConfig {
            deadline_us: Some(100_000),
            ..Default::default()
        },
        scrub_bytes: scrub,
    }
}

fn run_faults(blob: &'static [u8], s: &FaultSetup, episodes: usize) -> device::Summary {
    let mut p = load(blob);
    device::run_on_faults(
        &mut Rig::new(),
        Driver::Policy(&mut p),
        &loop_cfg(episodes),
        s,
        &ProgressBar::hidden(),
    )
    .unwrap()
}

#[test]
fn dropped_frames_and_nan_states_in_the_loop() {
    let _serial = serial();
    let rates = FaultRates {
        drop: 0.05,
        nan: 0.01,
        seed: 39,
        ..Default::default()
    };
    let s = setup(rates, 256 << 10);
    let a = run_faults(f32_blob(), &s, 4);
    let t = firmware_sim::faults::FaultCounts::total(a.episodes.iter().map(|e| &e.faults));
    assert!(t.injected > 0);
    // every injected fault is one the guard saw, and it answered each from the last
    // valid observation (no episode had 4 in a row)
    assert_eq!(t.missing + t.non_finite, t.injected);
    assert_eq!(t.seen(), t.injected);
    assert_eq!(t.repeated + t.held + t.safe + t.no_action, t.injected);
    assert_eq!(t.unsafe_actions, 0);
    assert_eq!(t.integrity, 0, "no false alarm from the re-check");
    assert_eq!(a.heap_allocations_during_control, 0);
    // deterministic: the same seeds give the same faults and the same actions
    let b = run_faults(f32_blob(), &s, 4);
    assert_eq!(a.action_digest, b.action_digest);
    // and without faults the guard changes nothing: the plain loop's actions
    let mut p = load(f32_blob());
    let plain = device::run(Driver::Policy(&mut p), &loop_cfg(4)).unwrap();
    let clean = run_faults(f32_blob(), &setup(FaultRates::default(), 0), 4);
    assert_eq!(plain.action_digest, clean.action_digest);
    assert_ne!(plain.action_digest, a.action_digest);
}

#[test]
fn every_fault_kind_at_once_never_sends_an_unsafe_action() {
    let _serial = serial();
    let rates = FaultRates {
        drop: 0.1,
        delay: 0.1,
        zero: 0.1,
        corrupt: 0.1,
        nan: 0.1,
        overrun: 0.1,
        seed: 7,
    };
    let a = run_faults(f32_blob(), &setup(rates, 0), 2);
    let t = firmware_sim::faults::FaultCounts::total(a.episodes.iter().map(|e| &e.faults));
    assert_eq!(t.unsafe_actions, 0);
    for (what, n) in [
        ("missing", t.missing),
        ("stale", t.stale),
        ("NaN", t.non_finite),
        ("out of range", t.out_of_range),
        ("overrun", t.overrun),
        ("held", t.held),
    ] {
        assert!(n > 0, "{what}: {t:?}");
    }
    assert_eq!(a.heap_allocations_during_control, 0);
}

/// A small untrained image policy (down_dims 8, 16; generator weights), for the frame faults.
fn image_blob() -> &'static [u8] {
    static B: OnceLock<AlignedBytes> = OnceLock::new();
    B.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        wrist_convert::wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3).unwrap();
        let o = ConvertOptions {
            ddim_steps: Some(2),
            ..Default::default()
        };
        AlignedBytes::from_slice(&convert_dir(tmp.path(), &o).unwrap().blob)
    })
    .as_slice()
}

#[test]
fn blank_and_short_frames_are_answered_from_the_last_valid_frame() {
    let _serial = serial();
    let mut p = load(image_blob());
    let mut twin = load(image_blob());
    let n = p.config().image.frame_bytes();
    let frame = |k: usize| -> Vec<u8> { (0..n).map(|i| ((i * 31 + k * 17) % 251) as u8).collect() };
    let state = [200.0f32, 300.0];
    let mut g = Guard::new(&mut p, guard_cfg()).unwrap();
    let (mut a, mut b) = ([0.0f32; 2], [0.0f32; 2]);
    let blank = vec![0u8; n];
    let mut last = frame(0);
    for k in 0..12 {
        let f = frame(k);
        let (img, want): (&[u8], Option<Fault>) = match k {
            4 => (&blank, Some(Fault::FrameBlank { camera: 0 })),
            7 => (&f[..n - 96 * 3], None),
            _ => (&f, None),
        };
        let v = g.tick(
            Input::Fresh(Observation {
                images: &[img],
                state: &state,
                env_state: &[],
            }),
            None,
            &mut a,
            &NoClock,
        );
        match k {
            4 => assert_eq!(v.fault, want),
            7 => assert!(matches!(
                v.fault,
                Some(Fault::BadShape(Error::InputSize { what: "image", .. }))
            )),
            _ => {
                assert_eq!((v.source, v.fault), (Source::Policy, None));
                last = f.clone();
            }
        }
        if k == 4 || k == 7 {
            assert_eq!(v.source, Source::Repeated, "step {k}");
        }
        twin.select_action(
            &Observation {
                images: &[&last],
                state: &state,
                env_state: &[],
            },
            None,
            &mut b,
        )
        .unwrap();
        assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "step {k}");
    }
    // with the check off, a blank frame is an observation like any other
    let mut g = Guard::new(
        &mut p,
        GuardConfig {
            reject_blank_frames: false,
            ..guard_cfg()
        },
    )
    .unwrap();
    let v = g.tick(
        Input::Fresh(Observation {
            images: &[&blank],
            state: &state,
            env_state: &[],
        }),
        None,
        &mut a,
        &NoClock,
    );
    assert_eq!((v.source, v.fault), (Source::Policy, None));
}

#[test]
fn frame_faults_in_the_loop_of_an_image_policy() {
    let _serial = serial();
    let rates = FaultRates {
        zero: 0.1,
        corrupt: 0.1,
        drop: 0.05,
        seed: 11,
        ..Default::default()
    };
    let mut l = loop_cfg(1);
    l.max_steps = 60;
    let mut p = load(image_blob());
    let s = device::run_on_faults(
        &mut Rig::new(),
        Driver::Policy(&mut p),
        &l,
        &setup(rates, 0),
        &ProgressBar::hidden(),
    )
    .unwrap();
    let t = firmware_sim::faults::FaultCounts::total(s.episodes.iter().map(|e| &e.faults));
    assert!(t.blank > 0 && t.bad_shape > 0 && t.missing > 0, "{t:?}");
    assert_eq!(t.blank + t.bad_shape + t.missing, t.injected);
    assert_eq!(t.unsafe_actions, 0);
}
