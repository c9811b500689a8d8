//! Bad blobs and bad inputs give typed errors, never panics, and lose nothing.

use std::sync::OnceLock;
use wrist_convert::AlignedBytes;
use wrist_runtime::blob::{Blob, FORMAT_VERSION, PREAMBLE_LEN};
use wrist_runtime::{Error, Observation, Policy};
use wrist_tests::{fix_crc, rebuild_blob, tiny_checkpoint};

fn blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| tiny_checkpoint().expect("tiny checkpoint converts").1)
}

fn b_aligned() -> AlignedBytes {
    AlignedBytes::from_slice(blob())
}

fn load(bytes: &[u8]) -> Result<(), Error> {
    let a = AlignedBytes::from_slice(bytes);
    let mut arena = AlignedBytes::zeroed(64 << 20);
    Policy::new(a.as_slice(), arena.as_mut_slice()).map(|_| ())
}

fn u64_at(b: &[u8], o: usize) -> usize {
    u64::from_le_bytes(b[o..o + 8].try_into().unwrap()) as usize
}

#[test]
fn valid_blob_loads() {
    load(blob()).expect("the converter's blob loads");
}

#[test]
fn wrong_magic() {
    let mut b = blob().to_vec();
    b[0] = b'X';
    assert_eq!(load(&b), Err(Error::BadMagic));
}

#[test]
fn wrong_version() {
    let mut b = blob().to_vec();
    b[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    fix_crc(&mut b);
    assert_eq!(
        load(&b),
        Err(Error::UnsupportedVersion {
            found: FORMAT_VERSION + 1,
            supported: FORMAT_VERSION
        })
    );
}

#[test]
fn corrupted_byte_fails_checksum() {
    let b0 = blob();
    for pos in [20usize, PREAMBLE_LEN + 3, b0.len() / 2, b0.len() - 5] {
        let mut b = b0.to_vec();
        b[pos] ^= 0x40;
        match load(&b) {
            Err(Error::Checksum { .. })
            | Err(Error::InvalidField { .. })
            | Err(Error::Truncated { .. }) => {}
            other => panic!("flip at {pos}: {other:?}"),
        }
    }
    // a flip inside the weight section is caught by the CRC specifically
    let mut b = b0.to_vec();
    let mid = b.len() / 2;
    b[mid] ^= 1;
    assert!(matches!(load(&b), Err(Error::Checksum { .. })));
}

#[test]
fn truncated_at_every_section_boundary() {
    let b = blob();
    let header_end = PREAMBLE_LEN + u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let woff = u64_at(b, 16);
    let wlen = u64_at(b, 24);
    for cut in [
        0,
        1,
        8,
        31,
        32,
        33,
        header_end - 1,
        header_end,
        woff,
        woff + 1,
        woff + wlen / 2,
        woff + wlen,
        b.len() - 1,
    ] {
        let r = load(&b[..cut]);
        assert!(
            matches!(r, Err(Error::Truncated { .. })),
            "cut at {cut}: {r:?}"
        );
    }
    // trailing garbage is refused too: after the CRC only a 108-byte signature section may
    // follow (tests/tests/signed.rs has the signature cases)
    let mut long = b.to_vec();
    long.extend_from_slice(&[0; 8]);
    assert!(matches!(load(&long), Err(Error::SignatureSection { .. })));
}

#[test]
fn misaligned_blob_and_arena() {
    let b = blob();
    let mut shifted = AlignedBytes::zeroed(b.len() + 1);
    shifted.as_mut_slice()[1..].copy_from_slice(b);
    let mut arena = AlignedBytes::zeroed(64 << 20);
    assert_eq!(
        Policy::new(&shifted.as_slice()[1..], arena.as_mut_slice()).err(),
        Some(Error::Misaligned {
            what: "blob",
            align: 4
        })
    );
    let a = AlignedBytes::from_slice(b);
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need + 1);
    assert_eq!(
        Policy::new(a.as_slice(), &mut arena.as_mut_slice()[1..]).err(),
        Some(Error::Misaligned {
            what: "arena",
            align: 4
        })
    );
    let mut small = AlignedBytes::zeroed(need - 1);
    assert_eq!(
        Policy::new(a.as_slice(), small.as_mut_slice()).err(),
        Some(Error::ArenaTooSmall {
            needed: need as u64,
            got: need as u64 - 1
        })
    );
}

#[test]
fn hostile_headers() {
    let b = blob();
    // shape whose product overflows u64
    let r = load(&rebuild_blob(b, |_, e| e[0].shape = [u32::MAX; 4]));
    assert_eq!(r, Err(Error::TensorBounds { index: 0 }));
    // offset past the end of the weight section
    let r = load(&rebuild_blob(b, |_, e| {
        let last = e.len() - 1;
        e[last].offset += 1 << 30;
    }));
    assert!(matches!(r, Err(Error::TensorBounds { .. })), "{r:?}");
    // misaligned tensor offset
    let r = load(&rebuild_blob(b, |_, e| e[1].offset += 4));
    assert!(matches!(r, Err(Error::TensorBounds { index: 1 })), "{r:?}");
    // overlapping tensors
    let r = load(&rebuild_blob(b, |_, e| e[1].offset = e[0].offset));
    assert!(matches!(r, Err(Error::TensorBounds { index: 1 })), "{r:?}");
    // byte length that does not match the shape
    let r = load(&rebuild_blob(b, |_, e| e[2].len -= 4));
    assert!(matches!(r, Err(Error::TensorBounds { index: 2 })), "{r:?}");
    // absurd arena size
    let r = load(&rebuild_blob(b, |h, _| h.arena_bytes = u64::MAX));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "arena_bytes",
                ..
            })
        ),
        "{r:?}"
    );
    // arena size that disagrees with the plan
    let r = load(&rebuild_blob(b, |h, _| h.arena_bytes -= 4));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "arena_bytes",
                ..
            })
        ),
        "{r:?}"
    );
    // tensor count that disagrees with the table
    let r = load(&rebuild_blob(b, |_, e| {
        e.pop();
    }));
    assert!(matches!(r, Err(Error::HeaderDecode(_))), "{r:?}");
    let r = load(&rebuild_blob(b, |h, e| {
        e.pop();
        h.tensor_count -= 1;
    }));
    assert!(matches!(r, Err(Error::TensorCount { .. })), "{r:?}");
    // a tensor renamed / reshaped
    let r = load(&rebuild_blob(b, |_, e| e[3].name = "rgb_encoder.bogus"));
    assert_eq!(r, Err(Error::TensorName { index: 3 }));
    let r = load(&rebuild_blob(b, |_, e| {
        e[0].shape = [64, 3, 49, 1];
    }));
    assert!(
        matches!(r, Err(Error::TensorShape { index: 0, .. })),
        "{r:?}"
    );
    // config fields out of range
    let r = load(&rebuild_blob(b, |h, _| h.model.horizon = 15));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "horizon",
                ..
            })
        ),
        "{r:?}"
    );
    // regression (fuzzing, blob_header): n_groups 0 was a division by zero in validation
    let r = load(&rebuild_blob(b, |h, _| h.model.unet.n_groups = 0));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "n_groups",
                ..
            })
        ),
        "{r:?}"
    );
    let r = load(&rebuild_blob(b, |h, _| h.model.n_obs_steps = 0));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "n_obs_steps",
                ..
            })
        ),
        "{r:?}"
    );
    let r = load(&rebuild_blob(b, |h, _| {
        h.schedule.steps[0].sqrt_alpha_prod = f32::NAN
    }));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "schedule.steps",
                ..
            })
        ),
        "{r:?}"
    );
    let r = load(&rebuild_blob(b, |h, _| h.schedule.steps.clear()));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "schedule.steps",
                ..
            })
        ),
        "{r:?}"
    );
    let r = load(&rebuild_blob(b, |h, _| {
        if let wrist_runtime::config::Norm::MinMax { min, .. } = &mut h.norm.state {
            min[0] = f32::INFINITY;
        }
    }));
    assert!(
        matches!(r, Err(Error::NonFiniteWeight { what: "norm.state" })),
        "{r:?}"
    );
    // header_len pointing past the blob
    let mut h = b.to_vec();
    h[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    fix_crc(&mut h);
    assert!(matches!(
        load(&h),
        Err(Error::InvalidField {
            field: "header_len",
            ..
        })
    ));
    let mut h = b.to_vec();
    h[12..16].copy_from_slice(&(1u32 << 19).to_le_bytes());
    fix_crc(&mut h);
    assert!(matches!(
        load(&h),
        Err(Error::Truncated { .. }) | Err(Error::InvalidField { .. })
    ));
}

/// Tiny xorshift for reproducible mutations.
fn xorshift(s: &mut u64) -> u64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    *s
}

#[test]
fn random_header_mutations_never_panic() {
    let b = blob();
    let header_end = PREAMBLE_LEN + u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let mut s = 0x1234_5678_9abc_def0u64;
    let mut ok = 0;
    // The blob is ~45 MB (the ResNet18 trunk); each try re-checksums it, so keep the count modest
    // here (the fuzz targets run millions).
    const TRIES: usize = 200;
    let mut m = AlignedBytes::from_slice(b);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b_aligned().as_slice()).unwrap());
    for _ in 0..TRIES {
        let mb = m.as_mut_slice();
        mb[..header_end].copy_from_slice(&b[..header_end]);
        for _ in 0..(1 + xorshift(&mut s) % 4) {
            let pos = (xorshift(&mut s) as usize) % header_end;
            mb[pos] = xorshift(&mut s) as u8;
        }
        fix_crc(mb);
        if Policy::new(m.as_slice(), arena.as_mut_slice()).is_ok() {
            ok += 1;
        }
    }
    // Mutations that hit only padding or equivalent encodings may still load; most must not.
    assert!(ok < TRIES);
}

fn frame(cfg: &wrist_runtime::config::ModelConfig, v: u8) -> Vec<u8> {
    vec![v; cfg.image.frame_bytes()]
}

#[test]
fn bad_inputs_are_typed_errors_and_lose_nothing() {
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let img = frame(&cfg, 100);
    let mut act = [0.0f32; 2];
    let good = Observation {
        images: &[&img],
        state: &[200.0, 300.0],
        env_state: &[],
    };
    let short = &img[..img.len() - 3];
    let short_set = [short];
    let two = [img.as_slice(), img.as_slice()];
    let cases: Vec<(Observation<'_>, Option<Vec<f32>>, Error)> = vec![
        (
            Observation {
                images: &[],
                ..good
            },
            None,
            Error::InputSize {
                what: "camera frames",
                expected: 1,
                got: 0,
            },
        ),
        (
            Observation {
                images: &two,
                ..good
            },
            None,
            Error::InputSize {
                what: "camera frames",
                expected: 1,
                got: 2,
            },
        ),
        (
            Observation {
                images: &short_set,
                ..good
            },
            None,
            Error::InputSize {
                what: "image",
                expected: img.len() as u32,
                got: short.len() as u32,
            },
        ),
        (
            Observation {
                state: &[1.0],
                ..good
            },
            None,
            Error::InputSize {
                what: "state",
                expected: 2,
                got: 1,
            },
        ),
        (
            Observation {
                state: &[f32::NAN, 1.0],
                ..good
            },
            None,
            Error::NonFiniteInput {
                what: "state",
                index: 0,
            },
        ),
        (
            Observation {
                state: &[1.0, f32::INFINITY],
                ..good
            },
            None,
            Error::NonFiniteInput {
                what: "state",
                index: 1,
            },
        ),
        (
            good,
            Some(vec![0.0; 3]),
            Error::InputSize {
                what: "noise",
                expected: cfg.chunk_len() as u32,
                got: 3,
            },
        ),
        (
            good,
            Some({
                let mut n = vec![0.0; cfg.chunk_len()];
                n[5] = f32::NEG_INFINITY;
                n
            }),
            Error::NonFiniteInput {
                what: "noise",
                index: 5,
            },
        ),
    ];
    for (obs, noise, want) in &cases {
        assert_eq!(p.select_action(obs, noise.as_deref(), &mut act), Err(*want));
        let msg = want.to_string();
        assert!(!msg.is_empty());
    }
    assert_eq!(
        p.select_action(&good, None, &mut [0.0; 3]),
        Err(Error::InputSize {
            what: "action output",
            expected: 2,
            got: 3
        })
    );
    // After the errors the policy behaves exactly like a fresh one.
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let mut seq_a = Vec::new();
    for s in 0..10 {
        let im = frame(&cfg, 60 + 10 * s as u8);
        p.select_action(
            &Observation {
                images: &[&im],
                state: &[100.0 + s as f32, 250.0],
                env_state: &[],
            },
            Some(&noise),
            &mut act,
        )
        .unwrap();
        seq_a.extend_from_slice(&act);
    }
    let mut arena2 = AlignedBytes::zeroed(need);
    let mut q = Policy::new(a.as_slice(), arena2.as_mut_slice()).unwrap();
    let mut seq_b = Vec::new();
    for s in 0..10 {
        let im = frame(&cfg, 60 + 10 * s as u8);
        q.select_action(
            &Observation {
                images: &[&im],
                state: &[100.0 + s as f32, 250.0],
                env_state: &[],
            },
            Some(&noise),
            &mut act,
        )
        .unwrap();
        seq_b.extend_from_slice(&act);
    }
    assert_eq!(
        seq_a, seq_b,
        "bitwise equal after rejected inputs, and across instances"
    );
    // Out-of-range states are allowed (normalised values outside [-1, 1]).
    p.select_action(
        &Observation {
            images: &[&img],
            state: &[5000.0, -300.0],
            env_state: &[],
        },
        None,
        &mut act,
    )
    .unwrap();
    assert!(act.iter().all(|v| v.is_finite()));
}

#[test]
fn deterministic_across_runs_and_instances() {
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let run = |seed: u64| {
        let mut arena = AlignedBytes::zeroed(need);
        let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
        p.set_seed(seed);
        let cfg = p.config().clone();
        let mut out = Vec::new();
        let mut act = [0.0f32; 2];
        for rep in 0..2 {
            p.reset();
            for s in 0..9 {
                let im = frame(&cfg, 30 + 20 * s as u8);
                p.select_action(
                    &Observation {
                        images: &[&im],
                        state: &[50.0 * s as f32, 10.0 * rep as f32],
                        env_state: &[],
                    },
                    None,
                    &mut act,
                )
                .unwrap();
                out.extend(act.iter().map(|v| v.to_bits()));
            }
        }
        out
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn predict_chunk_equals_select_action_chunk() {
    // predict_chunk on a window equals the chunk select_action computes from the same queue.
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| (i as f32 * 0.71).cos())
        .collect();
    let f0 = frame(&cfg, 90);
    let mut act = [0.0f32; 2];
    p.select_action(
        &Observation {
            images: &[&f0],
            state: &[120.0, 140.0],
            env_state: &[],
        },
        Some(&noise),
        &mut act,
    )
    .unwrap();
    let from_queue = p.last_chunk().to_vec();
    let w = [
        Observation {
            images: &[&f0],
            state: &[120.0, 140.0],
            env_state: &[],
        },
        Observation {
            images: &[&f0],
            state: &[120.0, 140.0],
            env_state: &[],
        },
    ];
    let mut chunk = vec![0.0; cfg.chunk_len()];
    p.predict_chunk(&w, &noise, &mut chunk).unwrap();
    assert_eq!(chunk, from_queue);
    assert!(Blob::parse(a.as_slice()).is_ok());
}

#[test]
fn select_action_before_reset_equals_after_reset() {
    // A new Policy starts in the reset state: calling select_action without reset() first is
    // allowed and gives the same actions as after an explicit reset().
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let noise: Vec<f32> = (0..32).map(|i| (i as f32 * 0.3).sin()).collect();
    let run = |reset_first: bool| {
        let mut arena = AlignedBytes::zeroed(need);
        let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
        let cfg = p.config().clone();
        if reset_first {
            p.reset();
        }
        let mut out = Vec::new();
        let mut act = [0.0f32; 2];
        for s in 0..9 {
            let im = frame(&cfg, 40 + 5 * s as u8);
            p.select_action(
                &Observation {
                    images: &[&im],
                    state: &[60.0, 70.0 + s as f32],
                    env_state: &[],
                },
                Some(&noise),
                &mut act,
            )
            .unwrap();
            out.extend(act.iter().map(|v| v.to_bits()));
        }
        out
    };
    assert_eq!(run(false), run(true));
}

#[test]
fn wrong_channel_count_is_a_size_error() {
    // Frames are HWC u8 RGB: a 4-channel (RGBA) or 1-channel frame of the right H×W is refused.
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let hw = cfg.image.height as usize * cfg.image.width as usize;
    let mut act = [0.0f32; 2];
    for ch in [1usize, 4] {
        let im = vec![0u8; hw * ch];
        let r = p.select_action(
            &Observation {
                images: &[&im],
                state: &[0.0, 0.0],
                env_state: &[],
            },
            None,
            &mut act,
        );
        assert_eq!(
            r,
            Err(Error::InputSize {
                what: "image",
                expected: (hw * 3) as u32,
                got: (hw * ch) as u32
            })
        );
    }
}

#[test]
fn fuzz_regressions_replay() {
    // Inputs the fuzz targets once crashed on (tests/fixtures/fuzz-regressions), replayed
    // through the same entry points: each must now give an error, not a panic.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/fuzz-regressions");
    let weights = Blob::parse(b_aligned().as_slice())
        .unwrap()
        .weights()
        .to_vec();
    let w = AlignedBytes::from_slice(&weights);
    let mut n = 0;
    for f in std::fs::read_dir(dir).unwrap() {
        let f = f.unwrap().path();
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let data = std::fs::read(&f).unwrap();
        if name.starts_with("blob_header-") {
            assert!(Blob::from_sections(&data, w.as_slice()).is_err(), "{name}");
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn look_ahead_encoding_leaves_chunk_calls_one_encoder_pass_and_changes_no_bit() {
    // With the feature cache on, the frame of the call before a chunk is encoded in that call;
    // the chunk call then encodes only its own frame. Off, every chunk encodes every frame (as
    // LeRobot). Actions, chunks and features must be bit-identical either way.
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let run = |cache: bool| {
        let mut arena = AlignedBytes::zeroed(need);
        let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
        p.set_feature_cache(cache);
        p.set_seed(3);
        let cfg = p.config().clone();
        let (n_obs, n_act) = (cfg.n_obs_steps as usize, cfg.n_action_steps as usize);
        let mut bits = Vec::new();
        let mut per_call = Vec::new();
        let mut act = [0.0f32; 2];
        p.reset();
        for s in 0..3 * n_act + 2 {
            let im = frame(&cfg, (11 + 37 * s) as u8);
            let info = p
                .select_action(
                    &Observation {
                        images: &[&im],
                        state: &[20.0 * s as f32, 300.0 - s as f32],
                        env_state: &[],
                    },
                    None,
                    &mut act,
                )
                .unwrap();
            bits.extend(act.iter().map(|v| v.to_bits()));
            if info.chunk_computed {
                bits.extend(p.last_chunk().iter().map(|v| v.to_bits()));
                for k in 0..n_obs {
                    bits.extend(p.last_features(k).iter().map(|v| v.to_bits()));
                }
            }
            per_call.push((info.chunk_computed, info.frames_encoded));
        }
        (bits, per_call, n_obs, n_act)
    };
    let (on, calls_on, n_obs, n_act) = run(true);
    let (off, calls_off, _, _) = run(false);
    assert_eq!(on, off, "look-ahead must not change a bit");
    assert_eq!(n_obs, 2, "the test case is the Push-T config");
    for (s, &(chunk, enc)) in calls_on.iter().enumerate() {
        let before_chunk = (s + 1) % n_act == 0;
        let want = if chunk || before_chunk { 1 } else { 0 };
        assert_eq!(chunk, s % n_act == 0, "call {s}");
        assert_eq!(enc, want, "call {s}: frames encoded with look-ahead");
    }
    for (s, &(chunk, enc)) in calls_off.iter().enumerate() {
        assert_eq!(
            enc,
            if chunk { n_obs as u32 } else { 0 },
            "call {s}: cache off"
        );
    }
}

#[test]
fn resumable_chunk_api_errors_and_replacement() {
    use wrist_runtime::ChunkProgress;
    let a = AlignedBytes::from_slice(blob());
    let need = Policy::arena_bytes(a.as_slice()).unwrap();
    let mut arena = AlignedBytes::zeroed(need);
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    let total = p.header().schedule.steps.len();
    let noise: Vec<f32> = (0..cfg.chunk_len())
        .map(|i| (i as f32 * 0.4).sin())
        .collect();
    let f0 = frame(&cfg, 77);
    let o = Observation {
        images: &[&f0],
        state: &[200.0, 210.0],
        env_state: &[],
    };
    let w = vec![o; cfg.n_obs_steps as usize];
    // nothing in progress
    assert_eq!(p.chunk_progress(), None);
    assert_eq!(p.advance_chunk(1), Err(Error::NoChunkInProgress));
    // bad inputs are refused and start nothing
    assert!(matches!(
        p.begin_chunk(&w[..1], &noise),
        Err(Error::InputSize { .. })
    ));
    let mut bad = noise.clone();
    bad[3] = f32::NAN;
    assert!(matches!(
        p.begin_chunk(&w, &bad),
        Err(Error::NonFiniteInput {
            what: "noise",
            index: 3
        })
    ));
    assert_eq!(p.chunk_progress(), None);
    p.begin_chunk(&w, &noise).unwrap();
    assert_eq!(
        p.chunk_progress(),
        Some(ChunkProgress {
            steps_done: 0,
            steps_total: total,
            ops_done: 0,
            ops_per_step: p.plan().unet_ops,
        })
    );
    assert_eq!(p.advance_chunk(1).unwrap().steps_done, 1);
    // a refused begin_chunk leaves the chunk in progress alone
    assert!(p.begin_chunk(&w, &bad).is_err());
    assert_eq!(p.chunk_progress().unwrap().steps_done, 1);
    // a synchronous select_action chunk replaces it
    let mut act = [0.0f32; 2];
    let info = p.select_action(&o, Some(&noise), &mut act).unwrap();
    assert!(info.chunk_computed);
    assert_eq!(p.chunk_progress(), None);
    assert_eq!(p.advance_chunk(1), Err(Error::NoChunkInProgress));
    // and the chunk that select_action computed equals the piecewise one on its window
    let sync = p.last_chunk().to_vec();
    p.begin_chunk(&w, &noise).unwrap();
    while !p.advance_chunk(1).unwrap().is_ready() {}
    assert_eq!(p.last_chunk(), &sync[..]);
    assert!(!Error::NoChunkInProgress.to_string().is_empty());
}

/// The env-state golden case's blob (camera + 16-value environment state), DDIM 2 steps.
fn env_state_blob() -> Vec<u8> {
    let c = wrist_tests::materialize("env-state").expect("fixture rebuilds");
    wrist_convert::convert_dir(
        &c.model_dir(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(2),
            ..Default::default()
        },
    )
    .expect("converts")
    .blob
}

/// A model with an environment state refuses observations without one, of the wrong length or
/// with a non-finite value (select_action and begin_chunk alike), and keeps working after; a
/// model without one refuses an environment state. A header whose env-state statistics do not
/// match its dimension is refused at load.
#[test]
fn environment_state_inputs_are_checked() {
    let bytes = env_state_blob();
    let a = AlignedBytes::from_slice(&bytes);
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
    let mut p = Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap();
    let cfg = p.config().clone();
    assert_eq!(cfg.env_state_dim, 16);
    assert_eq!(cfg.global_cond_dim(), 2 * (2 + 64 + 16));
    let img = frame(&cfg, 90);
    let env: Vec<f32> = (0..16).map(|j| 100.0 + 10.0 * j as f32).collect();
    let mut nan = env.clone();
    nan[3] = f32::NAN;
    let good = Observation {
        images: &[&img],
        state: &[200.0, 300.0],
        env_state: &env,
    };
    let size = |got| Error::InputSize {
        what: "environment state",
        expected: 16,
        got,
    };
    let cases = [
        (&[][..], size(0)),
        (&env[..15], size(15)),
        (
            &nan[..],
            Error::NonFiniteInput {
                what: "environment state",
                index: 3,
            },
        ),
    ];
    let mut act = [0.0f32; 2];
    let noise = vec![0.0f32; cfg.chunk_len()];
    for (e, want) in &cases {
        let o = Observation {
            env_state: e,
            ..good
        };
        assert_eq!(p.select_action(&o, None, &mut act), Err(*want));
        assert_eq!(p.begin_chunk(&[good, o], &noise), Err(*want));
        assert_eq!(p.queued_actions(), 0, "nothing was queued");
    }
    p.select_action(&good, Some(&noise), &mut act).unwrap();
    assert!(act.iter().all(|x| x.is_finite()));
    // the env part of global_cond is the normalised env state (MIN_MAX), after the features
    let gc = p.last_global_cond();
    let norm = &p.header().norm.env_state;
    for s in 0..2 {
        for j in 0..16 {
            let want = wrist_runtime::normalize::normalize(norm, j, env[j]);
            assert_eq!(gc[s * 82 + 66 + j].to_bits(), want.to_bits());
        }
    }

    // a model without an environment state
    let b = b_aligned();
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut q = Policy::new(b.as_slice(), arena.as_mut_slice()).unwrap();
    let img = frame(q.config(), 90);
    let o = Observation {
        images: &[&img],
        state: &[1.0, 2.0],
        env_state: &env,
    };
    assert_eq!(
        q.select_action(&o, None, &mut act),
        Err(Error::InputSize {
            what: "environment state",
            expected: 0,
            got: 16
        })
    );

    // statistics of the wrong length; a dimension past the limit
    let r = load(&rebuild_blob(&bytes, |h, _| {
        if let wrist_runtime::config::Norm::MinMax { min, .. } = &mut h.norm.env_state {
            min.pop();
        }
    }));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "norm.env_state",
                ..
            })
        ),
        "{r:?}"
    );
    let r = load(&rebuild_blob(&bytes, |h, _| h.model.env_state_dim = 33));
    assert!(
        matches!(
            r,
            Err(Error::InvalidField {
                field: "env_state_dim",
                ..
            })
        ),
        "{r:?}"
    );
}

/// A stored tensor holding NaN or ±inf (f32 weights, f16 weights, a bias) is refused when the
/// policy is bound, with the tensor and the element, even with a valid CRC: the portable
/// kernels' f16 conversion is exact only for finite values, and a non-finite weight would reach
/// the arm as NaN actions.
#[test]
fn non_finite_stored_tensors_are_refused_at_load() {
    use wrist_runtime::blob::DType;
    let tmp = tempfile::tempdir().unwrap();
    wrist_convert::wgen::synth_pusht_checkpoint(tmp.path(), &[8, 16], 3).unwrap();
    let f16 = wrist_convert::convert_dir(
        tmp.path(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(4),
            weights: wrist_convert::quant::WeightType::F16,
            ..Default::default()
        },
    )
    .unwrap()
    .blob;
    load(&f16).expect("the f16 blob loads");
    // (blob, dtype of the tensor to spoil, what its name contains, element, bytes written)
    type Case<'a> = (&'a [u8], DType, &'a str, usize, Vec<u8>);
    let nan32 = f32::NAN.to_le_bytes().to_vec();
    let inf32 = f32::NEG_INFINITY.to_le_bytes().to_vec();
    let cases: [Case<'_>; 5] = [
        (blob(), DType::F32, "weight", 7, nan32.clone()),
        (blob(), DType::F32, "bias", 0, inf32),
        (
            &f16,
            DType::F16,
            "weight",
            3,
            0x7c00u16.to_le_bytes().to_vec(),
        ), // +inf
        (
            &f16,
            DType::F16,
            "weight",
            0,
            0xfe01u16.to_le_bytes().to_vec(),
        ), // NaN
        (&f16, DType::F32, "bias", 1, nan32),
    ];
    for (b0, dtype, part, element, bytes) in cases {
        let a = AlignedBytes::from_slice(b0);
        let parsed = Blob::parse(a.as_slice()).unwrap();
        let woff = u64_at(b0, 16);
        let (index, e) = parsed
            .tensors()
            .map(|e| e.unwrap())
            .enumerate()
            .find(|(_, e)| e.dtype == dtype && e.name.contains(part))
            .expect("a tensor of that kind");
        let mut b = b0.to_vec();
        let at = woff + e.offset as usize + element * bytes.len();
        b[at..at + bytes.len()].copy_from_slice(&bytes);
        fix_crc(&mut b);
        assert_eq!(
            load(&b),
            Err(Error::NonFiniteTensor {
                index: index as u32,
                element: element as u32
            }),
            "{} ({dtype:?}) element {element}",
            e.name
        );
    }
}
