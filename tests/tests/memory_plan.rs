//! The liveness-based memory plan on every golden configuration: no two tensors alive at the same
//! op share bytes, every tensor fits the work region, the plan is at least the lower bound, and
//! the Push-T size (the pusht-full case) fits 1 MiB within 10 % of the bound. The same for the
//! plan that lets a chunk pause between UNet ops while an encoder run uses the arena
//! (`Pauses::Ops`): no UNet tensor kept across a pause shares bytes with an encoder tensor.

use std::path::Path;
use wrist_runtime::arena::{model_graph_for, plan, plan_for, Pauses};
use wrist_runtime::planner::conflict;

#[test]
fn golden_configs_plan_without_overlap() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/policy");
    let mut cases: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    cases.sort();
    let mut n = 0;
    for case in cases {
        let cfg_path = case.join("pretrained_model/config.json");
        let Ok(text) = std::fs::read_to_string(&cfg_path) else {
            continue;
        };
        let name = case.file_name().unwrap().to_string_lossy().to_string();
        let cfg = wrist_convert::lerobot::parse_config(&text)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .model;
        let mut steps_bytes = 0;
        for pauses in [Pauses::Steps, Pauses::Ops] {
            let mg = model_graph_for(&cfg, pauses);
            let p = plan_for(&cfg, pauses);
            assert_eq!(
                conflict(&mg.graph, &p.placement()),
                None,
                "{case:?} {pauses:?}"
            );
            let g = &mg.graph;
            if pauses == Pauses::Ops {
                // the conflict rule itself: kept UNet tensors vs encoder tensors
                let kept = (0..g.tensors().len())
                    .filter(|&t| g.crosses_pause(t))
                    .count();
                assert!(kept > 10, "{case:?}: {kept} kept tensors");
                for a in 0..g.tensors().len() {
                    for b in 0..g.tensors().len() {
                        if g.crosses_pause(a)
                            && g.phase_of(b) == wrist_runtime::planner::Phase::Encoder
                        {
                            assert!(g.conflicts(a, b));
                        }
                    }
                }
                if cfg.has_cameras() {
                    assert!(p.total_bytes > steps_bytes, "{case:?}");
                } else {
                    // no encoder runs beside a paused UNet call: pausing inside steps is free
                    assert_eq!(p.total_bytes, steps_bytes, "{case:?}");
                }
            } else {
                steps_bytes = p.total_bytes;
            }
            for (i, t) in g.tensors().iter().enumerate() {
                assert!(p.spans[i].0 + t.size <= p.work_len, "{case:?} tensor {i}");
            }
            assert!(p.total_bytes >= p.lower_bound_bytes);
            let ratio = p.total_bytes as f64 / p.lower_bound_bytes as f64;
            println!(
                "{name:<16} {pauses:?}: planned {:>9} B  lower bound {:>9} B  ratio {ratio:.4}  peak at {}",
                p.total_bytes,
                p.lower_bound_bytes,
                g.ops()[p.peak_op]
            );
            if name == "pusht-full" && pauses == Pauses::Steps {
                assert!(p.total_bytes <= 1 << 20, "{}", p.total_bytes);
                assert!(ratio <= 1.10, "{ratio}");
            }
            if pauses == Pauses::Ops {
                assert!(ratio <= 1.25, "{name} {pauses:?}: {ratio}");
            }
        }
        n += 1;
    }
    assert!(n >= 10, "found {n} golden configs");
}

/// The same plan with every tensor at its own offset (no reuse at all).
fn unshared(p: &wrist_runtime::arena::Plan) -> wrist_runtime::arena::Plan {
    let mut q = *p;
    let mut off = 0;
    for s in q.spans.iter_mut() {
        s.0 = off;
        off += s.1.div_ceil(4) * 4;
    }
    q.work_len = off;
    q
}

/// Aliasing check: the encoder and one UNet call give bit-identical outputs with the planned
/// (shared) offsets and with every tensor in its own buffer, for 1 to 4 UNet levels and the
/// BasicBlock (ResNet18, ResNet34) and Bottleneck (ResNet50) trunks.
#[test]
fn planned_buffers_give_the_unshared_results() {
    use wrist_runtime::blob::Blob;
    use wrist_runtime::policy::bind_model;
    use wrist_runtime::weights::BlobSource;
    for (dims, backbone) in [
        (&[8usize][..], "resnet18"),
        (&[8, 16], "resnet18"),
        (&[8, 16, 16, 32], "resnet18"),
        (&[8, 16], "resnet34"),
        (&[8, 16], "resnet50"),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        wrist_convert::wgen::synth_checkpoint(tmp.path(), dims, backbone, 5).unwrap();
        let c = wrist_convert::convert_dir(
            tmp.path(),
            &wrist_convert::ConvertOptions {
                ddim_steps: Some(2),
                ..Default::default()
            },
        )
        .unwrap();
        let bytes = wrist_convert::AlignedBytes::from_slice(&c.blob);
        let blob = Blob::parse(bytes.as_slice()).unwrap();
        let cfg = blob.header.model.clone();
        let mut src = BlobSource::new(&blob);
        let (enc, unet) = bind_model(&mut src, &cfg, blob.header.schedule.steps.len()).unwrap();
        let p = plan(&cfg);
        let q = unshared(&p);
        assert!(q.work_len > p.work_len);
        let frame: Vec<u8> = (0..cfg.image.frame_bytes())
            .map(|i| ((i * 37) % 253) as u8)
            .collect();
        let f = cfg.feature_dim();
        let mut outs = Vec::new();
        for pl in [&p, &q] {
            // garbage in the work region: nothing may read a buffer before writing it
            let mut work = vec![f32::NAN; pl.work_len];
            let mut feat = vec![0.0f32; f];
            enc[0].forward(
                &cfg,
                &blob.header.norm.images[0],
                pl,
                &frame,
                &mut work,
                &mut feat,
            );
            let g: Vec<f32> = (0..cfg.global_cond_dim())
                .map(|i| feat[i % f] + 0.01 * i as f32)
                .collect();
            let sample: Vec<f32> = (0..cfg.chunk_len())
                .map(|i| libm::sinf(0.3 * i as f32))
                .collect();
            let mut out = vec![0.0f32; cfg.chunk_len()];
            unet.forward(&cfg, pl, 1, &sample, &g, &mut work, &mut out);
            assert!(out.iter().all(|v| v.is_finite()), "{dims:?} {backbone}");
            let bits: Vec<u32> = feat.iter().chain(&out).map(|v| v.to_bits()).collect();
            outs.push(bits);
        }
        assert_eq!(outs[0], outs[1], "{dims:?} {backbone}");
    }
}
