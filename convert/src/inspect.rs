//! `wrist inspect`: what a blob holds — config, tensors and bytes by stage, arena, MACs.

use std::collections::BTreeMap;
use std::fmt::Write;
use wrist_runtime::blob::Blob;
use wrist_runtime::config::{conv_out, trunk_sides, ModelConfig, LAYER_CHANNELS};
use wrist_runtime::planner::Phase;

/// Multiply-accumulates per stage.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Macs {
    /// (stage, MACs) per image through the encoder.
    pub encoder: Vec<(String, u64)>,
    /// (stage, MACs) per UNet call (one denoising step), LeRobot's count (the timestep MLP
    /// included, though wrist folds it at conversion).
    pub unet: Vec<(String, u64)>,
}

impl Macs {
    /// Encoder MACs per image.
    pub fn encoder_total(&self) -> u64 {
        self.encoder.iter().map(|x| x.1).sum()
    }
    /// UNet MACs per step.
    pub fn unet_total(&self) -> u64 {
        self.unet.iter().map(|x| x.1).sum()
    }
    /// MACs the runtime executes per chunk with `ddim_steps` steps and `images` encoder runs.
    pub fn chunk_total(&self, ddim_steps: usize, images: usize) -> u64 {
        let folded = self
            .unet
            .iter()
            .find(|x| x.0 == "step encoder")
            .map_or(0, |x| x.1);
        self.encoder_total() * images as u64 + (self.unet_total() - folded) * ddim_steps as u64
    }
}

/// Counts conv / linear / matmul MACs the way `torch.utils.flop_counter` does (FLOPs/2).
pub fn macs(cfg: &ModelConfig) -> Macs {
    let mut m = Macs {
        encoder: Vec::new(),
        unet: unet_macs(cfg),
    };
    if cfg.has_cameras() {
        m.encoder = encoder_macs(cfg);
    }
    m
}

/// The encoder's MACs per image, by stage.
fn encoder_macs(cfg: &ModelConfig) -> Vec<(String, u64)> {
    let (eh, ew) = cfg.image.encoder_hw();
    let (sh, sw) = (trunk_sides(eh), trunk_sides(ew));
    let mut enc = Vec::new();
    enc.push(("conv1".to_string(), (64 * 3 * 49 * sh[0] * sw[0]) as u64));
    let bb = cfg.encoder.backbone;
    let mut cin = 64;
    for (l, &width) in LAYER_CHANNELS.iter().enumerate() {
        let (hi, wi) = (sh[l + 1], sw[l + 1]);
        let (ho, wo) = (sh[l + 2], sw[l + 2]);
        let c = bb.layer_out(l);
        let mut m = 0u64;
        for b in 0..bb.layers()[l] {
            let bin = if b == 0 { cin } else { c };
            // a Bottleneck's 1×1 conv1 runs at the block input's sides (before the stride)
            let (h1, w1) = if b == 0 { (hi, wi) } else { (ho, wo) };
            m += if bb.bottleneck() {
                (width * bin * h1 * w1 + width * width * 9 * ho * wo + c * width * ho * wo) as u64
            } else {
                (c * bin * 9 * ho * wo + c * c * 9 * ho * wo) as u64
            };
            if bb.has_downsample(l, b) {
                m += (c * bin * ho * wo) as u64;
            }
        }
        enc.push((format!("layer{}", l + 1), m));
        cin = c;
    }
    let k = cfg.encoder.num_keypoints as usize;
    let hw = sh[5] * sw[5];
    enc.push((
        "spatial softmax conv".into(),
        (k * bb.out_channels() * hw) as u64,
    ));
    enc.push(("keypoint expectation".into(), (k * hw * 2) as u64));
    enc.push(("head linear".into(), (4 * k * k) as u64));
    enc
}

/// The UNet's MACs per call, by stage (LeRobot's count: the step encoder included).
fn unet_macs(cfg: &ModelConfig) -> Vec<(String, u64)> {
    let u = &cfg.unet;
    let kk = u.kernel_size as usize;
    let cond = cfg.cond_dim();
    let e = u.step_embed_dim as usize;
    let film = |c: usize| if u.film_scale { 2 * c } else { c };
    let rb = |cin: usize, cout: usize, t: usize| -> u64 {
        let mut m = cout * cin * kk * t + cout * cout * kk * t + cond * film(cout);
        if cin != cout {
            m += cout * cin * t;
        }
        m as u64
    };
    let mut un = vec![("step encoder".to_string(), (2 * e * 4 * e) as u64)];
    let a = cfg.action_dim as usize;
    let levels = u.down_dims.len();
    let mut t = cfg.horizon as usize;
    for l in 0..levels {
        let ci = if l == 0 {
            a
        } else {
            u.down_dims[l - 1] as usize
        };
        let c = u.down_dims[l] as usize;
        let mut m = rb(ci, c, t) + rb(c, c, t);
        if l + 1 < levels {
            let to = conv_out(t, 3, 2, 1);
            m += (c * c * 3 * to) as u64;
            t = to;
        }
        un.push((format!("down.{l}"), m));
    }
    let dl = u.down_dims[levels - 1] as usize;
    un.push(("mid".into(), 2 * rb(dl, dl, t)));
    for i in 0..levels - 1 {
        let dout = u.down_dims[levels - 2 - i] as usize;
        let din = u.down_dims[levels - 1 - i] as usize;
        let m = rb(2 * din, dout, t) + rb(dout, dout, t) + (dout * dout * 4 * t) as u64;
        un.push((format!("up.{i}"), m));
        t *= 2;
    }
    let d0 = u.down_dims[0] as usize;
    un.push(("final".into(), (d0 * d0 * kk * t + a * d0 * t) as u64));
    un
}

/// Stage of a tensor name, for the byte table.
pub fn stage_of(name: &str) -> String {
    let parts: Vec<&str> = name.split('.').collect();
    if name.starts_with("rgb_encoder") {
        let i = parts.iter().position(|p| *p == "backbone");
        return match i.and_then(|i| parts.get(i + 1)) {
            Some(&"0") | Some(&"1") => "encoder.stem".into(),
            Some(l) => format!(
                "encoder.layer{}",
                l.parse::<usize>().map_or(0, |x| x.saturating_sub(3))
            ),
            None if name.contains(".pool.") => "encoder.spatial_softmax".into(),
            None => "encoder.head".into(),
        };
    }
    match parts.get(1) {
        Some(&"step_embedding") => "unet.step_embedding (folded)".into(),
        Some(&"down_modules") => format!("unet.down.{}", parts.get(2).unwrap_or(&"?")),
        Some(&"up_modules") => format!("unet.up.{}", parts.get(2).unwrap_or(&"?")),
        Some(&"mid_modules") => "unet.mid".into(),
        Some(&"final_conv") => "unet.final".into(),
        _ => "other".into(),
    }
}

fn fmt_int(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// Who signed a blob, and whether the signature verifies with the signer's own key (which
/// says the bytes are the ones that key signed; whether to trust the key is the loader's
/// question: `wrist inspect --trust`, `Policy::new_trusted`). `bytes` are the bytes `blob` was
/// parsed from.
pub fn signature_line(blob: &Blob<'_>, bytes: &[u8]) -> String {
    match blob.signature() {
        None => "signature   none (unsigned: loaders that require a trusted signer refuse it)"
            .to_string(),
        Some(sec) => {
            let ok = wrist_runtime::signature::verify(&bytes[..blob.total_len()], sec);
            let id = if sec.policy_id == [0; wrist_runtime::signature::POLICY_ID_LEN] {
                "none".to_string()
            } else {
                match wrist_runtime::signature::policy_id_str(&sec.policy_id) {
                    Some(n) => format!("{n:?}"),
                    None => crate::sign::hex(&sec.policy_id),
                }
            };
            format!(
                "signature   Ed25519 over SHA-512 by key {} (id {:016x}): {}\n\
                 counter     {} (anti-rollback: devices whose minimum is above it refuse the blob)\n\
                 policy id   {}",
                crate::sign::hex(&sec.signer),
                wrist_runtime::signature::key_id(&sec.signer),
                match ok {
                    Ok(()) => "verifies".to_string(),
                    Err(e) => format!("DOES NOT VERIFY ({e})"),
                },
                sec.security_counter,
                id
            )
        }
    }
}

/// The report `wrist inspect` prints.
pub fn report(blob: &Blob<'_>) -> String {
    let h = &blob.header;
    let m = &h.model;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "wrist policy blob, format v{}, {} bytes{}",
        wrist_runtime::blob::FORMAT_VERSION,
        fmt_int(blob.total_len() as u64),
        if blob.signature().is_some() {
            " + 128-byte signature section"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "config: n_obs_steps {} horizon {} n_action_steps {} state_dim {} action_dim {}{}",
        m.n_obs_steps,
        m.horizon,
        m.n_action_steps,
        m.state_dim,
        m.action_dim,
        if m.env_state_dim > 0 {
            format!(" env_state_dim {}", m.env_state_dim)
        } else {
            String::new()
        }
    );
    if m.has_cameras() {
        let _ = writeln!(
            s,
            "  image {}x{}{} crop {:?} → feature map {:?}; backbone {} {:?}; keypoints {} (features {} per camera); separate encoder per camera: {}",
            m.image.height,
            m.image.width,
            match m.image.resize {
                Some((h, w)) => format!(" resized to {h}x{w}"),
                None => String::new(),
            },
            m.image.crop,
            m.feature_map_hw(),
            m.encoder.backbone.name(),
            m.encoder.norm,
            m.encoder.num_keypoints,
            m.feature_dim(),
            m.encoder.separate_per_camera
        );
        let wl: Vec<usize> = (0..4)
            .filter(|l| (m.encoder.winograd_layers >> l) & 1 == 1)
            .map(|l| l + 1)
            .collect();
        let _ = writeln!(
            s,
            "  trunk 3×3 stride-1 convs as Winograd F(4×4, 3×3): {}",
            if wl.is_empty() {
                "none (direct convolution everywhere)".to_string()
            } else {
                format!("layers {wl:?}")
            }
        );
    } else {
        let _ = writeln!(
            s,
            "  no camera: no encoder; global_cond per step is [state, environment state]"
        );
    }
    let _ =
        writeln!(
        s,
        "  unet down_dims {:?} kernel {} n_groups {} step_embed {} FiLM {}; global_cond {} cond {}",
        m.unet.down_dims.as_slice(),
        m.unet.kernel_size,
        m.unet.n_groups,
        m.unet.step_embed_dim,
        if m.unet.film_scale { "scale+bias" } else { "bias" },
        m.global_cond_dim(),
        m.cond_dim()
    );
    let ts: Vec<u32> = h.schedule.steps.iter().map(|x| x.timestep).collect();
    let _ = writeln!(
        s,
        "  sampler DDIM eta 0, {} steps {:?} (of {} train timesteps); prediction {:?}; clip_sample {:?}",
        ts.len(),
        ts,
        h.schedule.num_train_timesteps,
        m.prediction,
        m.clip_sample
    );
    let _ = writeln!(
        s,
        "  cameras (frame order): {}",
        if h.cameras.is_empty() {
            "none".to_string()
        } else {
            h.cameras
                .iter()
                .map(|k| k.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        }
    );
    for (k, n) in h.cameras.iter().zip(&h.norm.images) {
        let _ = writeln!(s, "  normalisation: {k} {n:?}");
    }
    let _ = writeln!(
        s,
        "                 state {:?}\n                 action {:?}",
        h.norm.state, h.norm.action
    );
    if m.env_state_dim > 0 {
        let _ = writeln!(
            s,
            "                 environment state {:?}",
            h.norm.env_state
        );
    }
    let mut by_stage: BTreeMap<String, (usize, u64, u64)> = BTreeMap::new();
    let mut total = (0usize, 0u64, 0u64);
    for e in blob.tensors().flatten() {
        let st = by_stage.entry(stage_of(e.name)).or_default();
        st.0 += 1;
        st.1 += e.numel();
        st.2 += e.len;
        total = (total.0 + 1, total.1 + e.numel(), total.2 + e.len);
    }
    let _ = writeln!(
        s,
        "tensors: {} ({} values, {} bytes)",
        total.0,
        fmt_int(total.1),
        fmt_int(total.2)
    );
    for (k, (n, v, b)) in &by_stage {
        let _ = writeln!(
            s,
            "  {k:<34} {n:>4} tensors {:>14} values {:>15} bytes",
            fmt_int(*v),
            fmt_int(*b)
        );
    }
    let p = wrist_runtime::arena::plan(m);
    let g = wrist_runtime::arena::model_graph(m).graph;
    let persistent = 4 * p.work as u64;
    let _ = writeln!(
        s,
        "arena: {} bytes planned (frames {} + queues/cond/chunk {} + liveness-planned work {}, {} tensors over {} ops)",
        fmt_int(h.arena_bytes),
        fmt_int(p.frame_bytes as u64),
        fmt_int(persistent),
        fmt_int(4 * p.work_len as u64),
        g.tensors().len(),
        g.ops().len()
    );
    let _ = writeln!(
        s,
        "  lower bound {} bytes (most bytes alive at once, at {}); planned / lower bound = {:.4}",
        fmt_int(p.lower_bound_bytes as u64),
        g.ops()[p.lower_bound_op],
        p.total_bytes as f64 / p.lower_bound_bytes as f64
    );
    let _ = writeln!(
        s,
        "  planned peak at {} ({} bytes of work alive there)",
        g.ops()[p.peak_op],
        fmt_int(4 * g.live_at(p.peak_op) as u64)
    );
    let po = wrist_runtime::arena::plan_for(m, wrist_runtime::arena::Pauses::Ops);
    let go = wrist_runtime::arena::model_graph_for(m, wrist_runtime::arena::Pauses::Ops).graph;
    let _ = writeln!(
        s,
        "  per schedule: synchronous and chunk-ahead by whole DDIM steps {} bytes (a chunk paused between steps keeps only the chunk and cond regions); chunk-ahead by MACs (paused inside UNet steps) {} bytes, lower bound {} (the UNet tensors kept across a pause, at most {} bytes, beside an encoder run)",
        fmt_int(h.arena_bytes),
        fmt_int(po.total_bytes as u64),
        fmt_int(po.lower_bound_bytes as u64),
        fmt_int(
            4 * (po.unet_op0..go.ops().len())
                .map(|i| go.kept_after(i))
                .max()
                .unwrap_or(0) as u64
        )
    );
    let _ = writeln!(
        s,
        "  UNet ops per step: {} (pause points for chunk-ahead by MACs; the largest {} MACs)",
        po.unet_ops,
        fmt_int(
            po.unet_op_macs[..po.unet_ops]
                .iter()
                .copied()
                .max()
                .unwrap_or(0)
        )
    );
    for ph in [Phase::Encoder, Phase::Unet] {
        if ph == Phase::Encoder && !m.has_cameras() {
            continue;
        }
        let (live, op) = (0..g.ops().len())
            .filter(|&i| g.ops()[i].phase == ph)
            .map(|i| (g.live_at(i), i))
            .fold((0, 0), |b, x| if x.0 > b.0 { x } else { b });
        let _ = writeln!(
            s,
            "  {:<7} phase: at most {} bytes of work alive at once (at {})",
            if ph == Phase::Encoder {
                "encoder"
            } else {
                "UNet"
            },
            fmt_int(4 * live as u64),
            g.ops()[op]
        );
    }
    let mc = macs(m);
    if m.has_cameras() {
        let _ = writeln!(
            s,
            "MACs per image (encoder): {}",
            fmt_int(mc.encoder_total())
        );
    } else {
        let _ = writeln!(s, "MACs per image (encoder): none (no camera)");
    }
    for (k, v) in &mc.encoder {
        let _ = writeln!(s, "  {k:<24} {:>16}", fmt_int(*v));
    }
    let _ = writeln!(
        s,
        "MACs per denoising step (UNet, LeRobot count): {}",
        fmt_int(mc.unet_total())
    );
    for (k, v) in &mc.unet {
        let note = if k == "step encoder" {
            "  (folded at conversion: not run)"
        } else {
            ""
        };
        let _ = writeln!(s, "  {k:<24} {:>16}{note}", fmt_int(*v));
    }
    let n = h.schedule.steps.len();
    // every camera's frame of every observation step is encoded once per chunk
    let images = m.n_obs_steps as usize * m.n_cameras as usize;
    let _ = writeln!(
        s,
        "MACs per chunk run by wrist ({images} images = {} obs steps × {} camera{}, + {n} DDIM steps): {}",
        m.n_obs_steps,
        m.n_cameras,
        if m.n_cameras == 1 { "" } else { "s" },
        fmt_int(mc.chunk_total(n, images))
    );
    s
}
