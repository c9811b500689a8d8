//! Golden tests against the real LeRobot 0.6.1 (fixtures made by tests/reference/): convert each
//! case's checkpoint (weights regenerated from the skeleton), run the closed rollout, compare
//! features, global_cond, chunks and actions with the acceptance bounds.

use wrist_tests::{assert_within, materialize, run_golden, run_golden_winograd, run_golden_with};

fn golden(case: &str) {
    let c = materialize(case).expect("fixture rebuilds");
    let (e, b, _) = run_golden(&c.model_dir(), &c.io_path()).expect("rollout runs");
    assert_within(case, &e, &b);
}

#[test]
fn pusht_small() {
    golden("pusht-small");
}
#[test]
fn pusht_variant() {
    golden("pusht-variant");
}
#[test]
fn pusht_batchnorm() {
    golden("pusht-batchnorm");
}
#[test]
fn obs3_h32_k3() {
    golden("obs3-h32-k3");
}
#[test]
fn nonsquare_crop() {
    golden("nonsquare-crop");
}
#[test]
fn no_crop() {
    golden("no-crop");
}
#[test]
fn two_level() {
    golden("two-level");
}
#[test]
fn noclip_ddim5() {
    golden("noclip-ddim5");
}
#[test]
fn linear_vpred() {
    golden("linear-vpred");
}
#[test]
fn scaled_linear_sample() {
    golden("scaled-linear-sample");
}
#[test]
fn resize_crop() {
    golden("resize-crop");
}
#[test]
fn camera_480x640() {
    golden("camera-480x640");
}
#[test]
fn two_cameras() {
    golden("two-cameras");
}
#[test]
fn two_cameras_separate() {
    golden("two-cameras-separate");
}

/// Camera + `observation.environment_state` (the 16 gym-pusht block keypoints, MIN_MAX):
/// global_cond per step is [state, features, environment state], as LeRobot builds it.
#[test]
fn env_state() {
    golden("env-state");
}

/// `observation.environment_state` without a camera: no encoder, global_cond per step is
/// [state, environment state].
#[test]
fn env_state_only() {
    golden("env-state-only");
}

/// QUANTILES normalisation of state and action (q01/q99), image MEAN_STD.
#[test]
fn quantiles() {
    golden("quantiles");
}

/// QUANTILE10 normalisation of state and action (q10/q90: values outside the deciles map beyond
/// [−1, 1]), image MEAN_STD.
#[test]
fn quantile10() {
    golden("quantile10");
}

/// A torchvision resnet34 trunk: BasicBlocks, layers of 3, 4, 6, 3 blocks, GroupNorm.
#[test]
fn resnet34() {
    golden("resnet34");
}

/// A torchvision resnet50 trunk: Bottlenecks (1×1, 3×3 with the stride, 1×1 expanding 4×; a
/// downsample on the first block of every layer), a 2048-channel map into the SpatialSoftmax.
#[test]
fn resnet50() {
    golden("resnet50");
}

/// resnet50 with BatchNorm (eval statistics, folded into every conv, conv3/bn3 included).
#[test]
fn resnet50_batchnorm() {
    golden("resnet50-batchnorm");
}

/// resnet101: 23 Bottlenecks in layer 3.
#[test]
fn resnet101() {
    golden("resnet101");
}

/// resnet152: 50 Bottlenecks, the most blocks a trunk has (`MAX_BLOCKS`).
#[test]
fn resnet152() {
    golden("resnet152");
}

/// The full Push-T size (down_dims 512, 1024, 2048; 262.7 M parameters, a 1.05 GB checkpoint
/// generated at test time). Slow: `cargo test --release -p wrist-tests --test golden_policy -- --ignored`.
#[test]
#[ignore]
fn pusht_full() {
    golden("pusht-full");
}

/// A real-arm configuration: LeRobot's default diffusion config for a two-camera 6-DoF arm
/// (480×640 frames resized to 240×320, one BatchNorm ResNet18 per camera, horizon 64, 32 action
/// steps, down_dims 512/1024/2048; 277.8 M parameters, a 1.1 GB checkpoint generated at test
/// time; about 21 s in release).
#[test]
fn arm_6dof() {
    golden("arm-6dof");
}

/// Feature caching (each frame encoded once, frames the next chunk uses encoded in the call they
/// arrive: look-ahead) gives actions identical, bit for bit, to the re-encoding path (LeRobot's:
/// every queued frame encoded for every chunk), on golden cases. The encoder runs: with the
/// cache, one per distinct frame a chunk uses, plus the look-ahead frames of the last
/// n_obs_steps − 1 calls when the rollout ends just before a chunk (both rollouts do: 5 + 1 and
/// 4 + 2); without it, n_obs_steps per chunk.
#[test]
fn feature_cache_equals_reencoding() {
    for (case, cached, reencoded) in [("pusht-small", 5 + 1, 6), ("obs3-h32-k3", 4 + 2, 6)] {
        let c = materialize(case).unwrap();
        let (e1, b, on) = run_golden_with(&c.model_dir(), &c.io_path(), true).unwrap();
        let (_, _, off) = run_golden_with(&c.model_dir(), &c.io_path(), false).unwrap();
        assert_within(case, &e1, &b);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&on.action), bits(&off.action), "{case}: actions");
        assert_eq!(bits(&on.chunk), bits(&off.chunk), "{case}: chunks");
        assert_eq!(bits(&on.features), bits(&off.features), "{case}: features");
        assert_eq!(
            (on.frames_encoded, off.frames_encoded),
            (cached, reencoded),
            "{case}: encoder runs"
        );
    }
}

/// A chunk denoised piecewise (`begin_chunk`, then `advance_chunk` by 1, 2 or 3 DDIM steps per
/// call, with an encoder pass on another frame and a UNet step on another sample between the
/// calls: they use the same work region) has the bits of the uninterrupted chunk on the same
/// window and noise — and that chunk is the golden rollout's first chunk, which matches LeRobot.
#[test]
fn resumable_chunk_equals_uninterrupted_chunk() {
    use wrist_runtime::{Observation, Policy};
    for case in ["pusht-small", "obs3-h32-k3"] {
        let c = materialize(case).unwrap();
        let (e, b, golden) = run_golden_with(&c.model_dir(), &c.io_path(), true).unwrap();
        assert_within(case, &e, &b);
        let inputs = wrist_convert::rollout::read_inputs(&c.io_path()).unwrap();
        let conv = wrist_convert::convert_dir(
            &c.model_dir(),
            &wrist_convert::ConvertOptions {
                ddim_steps: inputs.ddim_steps,
                ..Default::default()
            },
        )
        .unwrap();
        let blob = wrist_convert::AlignedBytes::from_slice(&conv.blob);
        let mut arena =
            wrist_convert::AlignedBytes::zeroed(Policy::arena_bytes(blob.as_slice()).unwrap());
        let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
        let cfg = p.config().clone();
        let (fl, sd, n) = (cfg.image.frame_bytes(), inputs.state_dim, cfg.chunk_len());
        let n_obs = cfg.n_obs_steps as usize;
        // the first chunk's window: after a reset, n_obs copies of observation 0
        let first = [&inputs.images[..fl]];
        let window: Vec<Observation<'_>> = (0..n_obs)
            .map(|_| Observation {
                images: &first,
                state: &inputs.states[..sd],
                env_state: &[],
            })
            .collect();
        let noise = &inputs.noise[..n];
        let mut whole = vec![0.0f32; n];
        p.predict_chunk(&window, noise, &mut whole).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&whole),
            bits(&golden.chunk[..n]),
            "{case}: first chunk"
        );
        let total = p.header().schedule.steps.len();
        let other_frame = &inputs.images[fl..2 * fl];
        let mut feat = vec![0.0f32; cfg.feature_dim()];
        let mut scratch = vec![0.0f32; n];
        for per_call in [1usize, 2, 3] {
            p.begin_chunk(&window, noise).unwrap();
            let mut calls = 0;
            loop {
                let pr = p.advance_chunk(per_call).unwrap();
                calls += 1;
                assert_eq!(pr.steps_done, (calls * per_call).min(total));
                if pr.is_ready() {
                    break;
                }
                // between calls: other work in the same work region
                p.encode_frame(other_frame, &mut feat).unwrap();
                p.unet_step(0, &whole, &mut scratch).unwrap();
            }
            assert_eq!(calls, total.div_ceil(per_call), "{case}: calls");
            assert_eq!(
                bits(p.last_chunk()),
                bits(&whole),
                "{case}: {per_call} per call"
            );
            // a ready chunk stays as it is
            assert!(p.advance_chunk(5).unwrap().is_ready());
            assert_eq!(bits(p.last_chunk()), bits(&whole));
        }

        // Paused inside UNet steps (a MAC budget per call), with a whole encoder pass on
        // another frame in every pause: the arena laid out for it keeps the UNet tensors alive
        // across a pause apart from the encoder's.
        use wrist_runtime::arena::Pauses;
        use wrist_runtime::Work;
        let mut arena = wrist_convert::AlignedBytes::zeroed(
            wrist_runtime::arena::plan_for(&cfg, Pauses::Ops).total_bytes,
        );
        let mut p = Policy::new(blob.as_slice(), arena.as_mut_slice()).unwrap();
        p.set_pauses(Pauses::Ops).unwrap();
        let plan = *p.plan();
        let step: u64 = plan.unet_op_macs[..plan.unet_ops].iter().sum();
        for macs in [1, step / 5, step / 2 + 1, 2 * step + step / 3] {
            p.begin_chunk(&window, noise).unwrap();
            let mut calls = 0;
            let mut paused_inside = 0;
            loop {
                let pr = p.advance_chunk_by(Work::Macs(macs)).unwrap();
                calls += 1;
                if pr.is_ready() {
                    break;
                }
                paused_inside += (pr.ops_done > 0) as usize;
                p.encode_frame(other_frame, &mut feat).unwrap();
            }
            assert!(
                paused_inside > 0,
                "{case}: {macs} MACs never paused inside a step"
            );
            assert_eq!(
                calls,
                wrist_runtime::schedule::ticks_per_chunk(Work::Macs(macs), &plan, total)
            );
            assert_eq!(
                bits(p.last_chunk()),
                bits(&whole),
                "{case}: {macs} MACs per call"
            );
        }
        // a UNet step run in a pause inside a step replaces the work region: the chunk is gone
        p.begin_chunk(&window, noise).unwrap();
        assert!(p.advance_chunk_by(Work::Macs(step / 3)).unwrap().ops_done > 0);
        p.unet_step(0, &whole, &mut scratch).unwrap();
        assert_eq!(
            p.advance_chunk_by(Work::Macs(1)),
            Err(wrist_runtime::Error::NoChunkInProgress)
        );
    }
}

/// Two and three kernel threads give the bits of one (each thread computes whole output panels
/// with the same tiles and reduction order), on a golden case that matches LeRobot.
#[test]
fn threads_give_the_same_bits_on_a_golden_case() {
    use wrist_runtime::kernels::set_threads;
    let c = materialize("pusht-small").unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(set_threads(1), 1);
    let (e, b, one) = run_golden_with(&c.model_dir(), &c.io_path(), true).unwrap();
    assert_within("pusht-small", &e, &b);
    for t in [3, 2] {
        assert_eq!(set_threads(t), t);
        let (_, _, out) = run_golden_with(&c.model_dir(), &c.io_path(), true).unwrap();
        set_threads(1);
        assert_eq!(bits(&out.action), bits(&one.action), "{t} threads: actions");
        assert_eq!(bits(&out.chunk), bits(&one.chunk), "{t} threads: chunks");
        assert_eq!(
            bits(&out.features),
            bits(&one.features),
            "{t} threads: features"
        );
    }
}

/// The golden cases run with the default Winograd layers (1 and 2); here every trunk layer as
/// Winograd and none at all, on GroupNorm and folded-BatchNorm trunks of BasicBlocks and of
/// Bottlenecks, within the same bounds.
#[test]
fn winograd_everywhere_and_nowhere_meet_the_bounds() {
    for case in [
        "pusht-small",
        "pusht-batchnorm",
        "resnet34",
        "resnet50-batchnorm",
    ] {
        let c = materialize(case).unwrap();
        let (all, b, a) =
            run_golden_winograd(&c.model_dir(), &c.io_path(), true, Some(0b1111)).unwrap();
        assert_within(&format!("{case}, Winograd layers 1-4"), &all, &b);
        let (none, b, n) =
            run_golden_winograd(&c.model_dir(), &c.io_path(), true, Some(0)).unwrap();
        assert_within(&format!("{case}, no Winograd"), &none, &b);
        // the same policy either way, to the rounding of the transforms
        let d = wrist_tests::max_abs_diff(&a.features, &n.features);
        assert!(
            d <= 1e-4,
            "{case}: features differ by {d:.3e} between Winograd and direct"
        );
    }
}

/// A policy with room for 8 trunk blocks (`Policy<'_, 8>`, what a ResNet18-only firmware
/// holds) gives pusht-small's outputs bit for bit and refuses a resnet34 blob by name before
/// touching anything.
#[test]
fn block_bounded_policy_runs_resnet18_and_refuses_deeper_trunks() {
    use wrist_convert::{convert_dir, AlignedBytes, ConvertOptions};
    use wrist_runtime::{Error, Policy};
    let conv = |case: &str| {
        let c = materialize(case).unwrap();
        let io = wrist_convert::rollout::read_inputs(&c.io_path()).unwrap();
        let blob = convert_dir(
            &c.model_dir(),
            &ConvertOptions {
                ddim_steps: io.ddim_steps,
                ..Default::default()
            },
        )
        .unwrap()
        .blob;
        (AlignedBytes::from_slice(&blob), io)
    };
    let (b, io) = conv("pusht-small");
    let mut a1 = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut a2 = AlignedBytes::zeroed(Policy::arena_bytes(b.as_slice()).unwrap());
    let mut full = Policy::new(b.as_slice(), a1.as_mut_slice()).unwrap();
    let mut small: Policy<'_, 8> = Policy::new_bounded(b.as_slice(), a2.as_mut_slice()).unwrap();
    let n = full.config().chunk_len();
    let (mut c1, mut c2) = (vec![0.0f32; n], vec![0.0f32; n]);
    let frame = &io.images[..full.plan().frame_len];
    let obs = wrist_runtime::Observation {
        images: &[frame],
        state: &io.states[..2],
        env_state: &[],
    };
    let window = [obs, obs];
    full.predict_chunk(&window, &io.noise[..n], &mut c1)
        .unwrap();
    small
        .predict_chunk(&window, &io.noise[..n], &mut c2)
        .unwrap();
    assert_eq!(c1, c2);
    // 33,624 B against 87,384 B on x86_64
    assert!(std::mem::size_of::<Policy<'_, 8>>() * 2 < std::mem::size_of::<Policy>());
    let (deep, _) = conv("resnet34");
    let mut a3 = AlignedBytes::zeroed(Policy::arena_bytes(deep.as_slice()).unwrap());
    let r: Result<Policy<'_, 8>, Error> = Policy::new_bounded(deep.as_slice(), a3.as_mut_slice());
    assert!(matches!(
        r,
        Err(Error::InvalidField {
            field: "vision_backbone",
            ..
        })
    ));
}
