//! Unit tests of the memory plan: the overlap check, alignment, the lower bound and the
//! capacities over a sweep of configs and every backbone.

use super::*;
use crate::config::*;
use crate::planner::{self, Phase, NONE};
use heapless::Vec;

/// A test config: n_obs 2, n_action 8, state/action dim 2, GroupNorm, 32 keypoints.
pub(crate) fn cfg(
    dims: &[u32],
    h: u16,
    w: u16,
    crop: Option<(u16, u16)>,
    horizon: u16,
) -> ModelConfig {
    ModelConfig {
        n_obs_steps: 2,
        horizon,
        n_action_steps: 8,
        state_dim: 2,
        action_dim: 2,
        image: ImageConfig {
            height: h,
            width: w,
            resize: None,
            crop,
        },
        encoder: EncoderConfig {
            norm: BackboneNorm::GroupNorm,
            num_keypoints: 32,
            separate_per_camera: false,
            winograd_layers: crate::config::DEFAULT_WINOGRAD_LAYERS,
            backbone: Backbone::ResNet18,
        },
        unet: UnetConfig {
            down_dims: Vec::from_slice(dims).unwrap(),
            kernel_size: 5,
            n_groups: 8,
            step_embed_dim: 128,
            film_scale: true,
        },
        prediction: PredictionType::Epsilon,
        clip_sample: Some(1.0),
        env_state_dim: 0,
        n_cameras: 1,
    }
}

fn check(c: &ModelConfig) -> Plan {
    c.validate().unwrap();
    let mg = model_graph(c);
    let g = &mg.graph;
    let p = plan(c);
    assert_eq!(planner::conflict(g, &p.placement()), None, "{c:?}");
    for (i, t) in g.tensors().iter().enumerate() {
        assert!(p.spans[i].0 + t.size <= p.work_len);
        assert_eq!(p.spans[i].0 % planner::ALIGN_ELEMS, 0);
    }
    assert!(p.total_bytes >= p.lower_bound_bytes);
    assert_eq!(p, plan(c), "deterministic");
    p
}

/// An environment state without a camera: no encoder op or tensor, no frame bytes, the
/// plan at its bound; without the environment state, or with an image config other than
/// NO_CAMERA, the config is refused.
#[test]
fn no_camera_plans_the_unet_alone() {
    let mut c = cfg(&[64, 128, 256], 96, 96, Some((84, 84)), 16);
    c.n_cameras = 0;
    c.env_state_dim = 16;
    assert_eq!(
        c.validate(),
        Err(("image", "must be ImageConfig::NO_CAMERA without a camera"))
    );
    c.image = ImageConfig::NO_CAMERA;
    let p = check(&c);
    let mg = model_graph(&c);
    assert!(mg.graph.ops().iter().all(|o| o.phase == Phase::Unet));
    assert_eq!(mg.encoder, EncoderIds::NONE);
    assert_eq!((p.frame_bytes, p.frame_len, p.unet_op0), (0, 0, 0));
    assert_eq!(p.features, p.cond, "an empty feature cache");
    assert_eq!(p.total_bytes, p.lower_bound_bytes);
    assert_eq!(c.global_cond_dim(), 2 * (2 + 16));
    // the UNet's plan is the camera model's UNet phase: the same work at most
    let mut cam = cfg(&[64, 128, 256], 96, 96, Some((84, 84)), 16);
    cam.env_state_dim = 16;
    assert!(p.work_len <= plan(&cam).work_len);
    c.env_state_dim = 0;
    assert_eq!(c.validate().unwrap_err().0, "n_cameras");
}

#[test]
fn capacity_at_four_levels() {
    let c = cfg(&[32, 64, 128, 256], 96, 96, Some((84, 84)), 32);
    let mg = model_graph(&c);
    // the most any config needs (4 levels of distinct widths, action_dim ≠ down_dims[0])
    assert_eq!((mg.graph.tensors().len(), mg.graph.ops().len()), (155, 108));
    assert!(mg.graph.tensors().len() <= planner::MAX_TENSORS);
    assert!(mg.graph.ops().len() <= planner::MAX_OPS);
    check(&c);
}

#[test]
fn capacity_at_resnet152_and_four_levels() {
    let mut c = cfg(&[32, 64, 128, 256], 96, 96, Some((84, 84)), 32);
    c.encoder.backbone = Backbone::ResNet152;
    let mg = model_graph(&c);
    // the most any config needs: 50 Bottlenecks (4 tensors each, + d on the first block
    // of each layer, + its gathered input in layers 2–4) and the 4-level UNet
    assert_eq!((mg.graph.tensors().len(), mg.graph.ops().len()), (324, 284));
    assert!(mg.graph.tensors().len() <= planner::MAX_TENSORS);
    assert!(mg.graph.ops().len() <= planner::MAX_OPS);
    check(&c);
}

#[test]
fn every_backbone_plans_within_the_bound() {
    extern crate std;
    for bb in Backbone::ALL {
        for (h, w, crop) in [
            (96, 96, Some((84, 84))),
            (81, 121, Some((64, 96))),
            (4, 4, None),
        ] {
            for pauses in [Pauses::Steps, Pauses::Ops] {
                let mut c = cfg(&[64, 128, 256], h, w, crop, 16);
                c.encoder.backbone = bb;
                let p = check(&c);
                let pp = plan_for(&c, pauses);
                let g = model_graph_for(&c, pauses).graph;
                assert_eq!(planner::conflict(&g, &pp.placement()), None);
                let blocks = pp.encoder.blocks;
                assert_eq!(
                    blocks.iter().filter(|b| b.o != NONE).count(),
                    bb.blocks(),
                    "{bb:?}"
                );
                if (h, pauses) == (96, Pauses::Steps) {
                    std::println!(
                        "{}: planned {} B, lower bound {} B, ratio {:.4}",
                        bb.name(),
                        p.total_bytes,
                        p.lower_bound_bytes,
                        p.total_bytes as f64 / p.lower_bound_bytes as f64
                    );
                }
            }
        }
    }
}

#[test]
fn sweep() {
    extern crate std;
    let mut worst = (0.0f64, 0, 0, cfg(&[64], 96, 96, None, 16));
    let dims: [&[u32]; 5] = [
        &[64],
        &[64, 128],
        &[64, 128, 256],
        &[512, 1024, 2048],
        &[16, 32, 64, 64],
    ];
    for d in dims {
        for (h, w, crop) in [
            (96, 96, Some((84, 84))),
            (96, 96, None),
            (81, 121, Some((64, 96))),
            (4, 4, None),
            (33, 17, Some((31, 9))),
        ] {
            for (horizon, a, film_scale) in [(16u16, 2u16, true), (32, 16, false), (64, 7, true)] {
                let mut c = cfg(d, h, w, crop, horizon);
                // action_dim 16 == down_dims[0] of the last set: no residual conv there
                c.action_dim = a;
                c.unet.film_scale = film_scale;
                for k in [1u16, 3, 5] {
                    c.unet.kernel_size = k;
                    for kp in [1u16, 32, 64] {
                        c.encoder.num_keypoints = kp;
                        let p = check(&c);
                        let r = p.total_bytes as f64 / p.lower_bound_bytes as f64;
                        if r > worst.0 {
                            worst = (r, p.total_bytes, p.lower_bound_bytes, c.clone());
                        }
                    }
                }
            }
        }
    }
    assert!(worst.0 <= 1.10);
    std::println!(
        "worst planned/lower bound over the sweep: {:.4} ({} / {} B) for {:?}",
        worst.0,
        worst.1,
        worst.2,
        worst.3
    );
}

#[test]
fn winograd_scratch_grows_into_room_and_never_grows_the_arena() {
    use crate::layout::{winograd_rows_in, winograd_scratch_len};
    for dims in [&[64u32, 128, 256][..], &[512, 1024, 2048]] {
        for pauses in [Pauses::Steps, Pauses::Ops] {
            let mut c = cfg(dims, 96, 96, Some((84, 84)), 16);
            c.encoder.winograd_layers = 0;
            let direct = plan_for(&c, pauses).total_bytes;
            for layers in [0b0001, 0b0011, 0b0111, 0b1111] {
                c.encoder.winograd_layers = layers;
                let p = plan_for(&c, pauses);
                assert_eq!(
                    p.total_bytes, direct,
                    "{dims:?} {pauses:?} layers {layers:#06b}"
                );
                // layer 2 block 1 conv 1 (128 channels, 11×11): room for the whole map
                if layers & 0b10 != 0 {
                    let len = p.span(p.encoder.blocks[3].px).1;
                    assert!(len > winograd_scratch_len(128, 128, 1, 11));
                    assert_eq!(
                        winograd_rows_in(128, 128, 11, 11, len),
                        3,
                        "{dims:?} {pauses:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn pusht_size_fits_and_is_near_the_bound() {
    extern crate std;
    for dims in [&[64u32, 128, 256][..], &[512, 1024, 2048]] {
        let c = cfg(dims, 96, 96, Some((84, 84)), 16);
        let p = check(&c);
        let g = model_graph(&c).graph;
        let ratio = p.total_bytes as f64 / p.lower_bound_bytes as f64;
        std::println!(
            "down_dims {dims:?}: planned {} B, lower bound {} B (at {}), ratio {ratio:.4}, peak at {}",
            p.total_bytes,
            p.lower_bound_bytes,
            g.ops()[p.lower_bound_op],
            g.ops()[p.peak_op]
        );
        assert!(p.total_bytes <= 1 << 20, "{} B", p.total_bytes);
        assert!(ratio <= 1.10, "{ratio}");
    }
}
