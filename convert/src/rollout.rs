//! The closed rollout of `shared/golden/README.md`, as `wrist run` performs it: `reset()`, then
//! `select_action` on frame s and state s (and environment state s, `obs.env_state`, when the
//! inputs have one) for s = 0..S−1, passing `noise[k]` whenever a chunk is
//! due (the k-th chunk). Outputs: `action` [S, A] (unnormalised), `chunk` [K, horizon, A]
//! (normalised), `features` [K, n_obs_steps, F], `global_cond` [K, G].

use anyhow::{anyhow, bail, Context, Result};
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;
use wrist_runtime::{Observation, Policy};

/// Inputs of a rollout.
#[derive(Clone, Debug)]
pub struct RolloutInputs {
    /// Frames, S × cameras × H × W × 3 u8 (each step's cameras in the model's order); empty
    /// for a model without a camera.
    pub images: Vec<u8>,
    /// Cameras per step (`obs.image` is [S, H, W, 3] for one, [S, N, H, W, 3] for N; 0
    /// without `obs.image`, which only inputs with `obs.env_state` may leave out).
    pub cameras: usize,
    /// (H, W).
    pub image_hw: (usize, usize),
    /// States, S × state_dim.
    pub states: Vec<f32>,
    /// state_dim.
    pub state_dim: usize,
    /// Environment states, S × env_state_dim (empty without `obs.env_state`).
    pub env_states: Vec<f32>,
    /// env_state_dim (0 without `obs.env_state`).
    pub env_state_dim: usize,
    /// Initial noise, K × horizon × A.
    pub noise: Vec<f32>,
    /// K.
    pub chunks: usize,
    /// S.
    pub steps: usize,
    /// `ddim_steps` from the metadata, when present.
    pub ddim_steps: Option<usize>,
}

/// Outputs of a rollout.
#[derive(Clone, Debug, Default)]
pub struct RolloutOutputs {
    /// S × A.
    pub action: Vec<f32>,
    /// K' × horizon × A (K' chunks were computed).
    pub chunk: Vec<f32>,
    /// K' × n_obs × F.
    pub features: Vec<f32>,
    /// K' × G.
    pub global_cond: Vec<f32>,
    /// Chunks computed.
    pub chunks: usize,
    /// Encoder runs.
    pub frames_encoded: usize,
}

/// Little-endian f32 values of a safetensors tensor's bytes.
pub(crate) fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Reads `obs.image`, `obs.state`, `noise`, `obs.env_state` when present, and the metadata from
/// an io.safetensors file.
pub fn read_inputs(path: &Path) -> Result<RolloutInputs> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (_, meta) =
        SafeTensors::read_metadata(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let get = |k: &str, dt: Dtype, rank: usize| -> Result<(Vec<usize>, Vec<u8>)> {
        let t = st
            .tensor(k)
            .map_err(|_| anyhow!("{}: missing tensor `{k}`", path.display()))?;
        if t.dtype() != dt || t.shape().len() != rank {
            bail!(
                "{}: `{k}` must be {dt:?} of rank {rank}, found {:?} {:?}",
                path.display(),
                t.dtype(),
                t.shape()
            );
        }
        Ok((t.shape().to_vec(), t.data().to_vec()))
    };
    let (ssh, states) = get("obs.state", Dtype::F32, 2)?;
    let (nsh, noise) = get("noise", Dtype::F32, 3)?;
    // one camera: [S, H, W, 3]; several: [S, N, H, W, 3]; none (a model with an environment
    // state only): no obs.image
    let (cameras, ish, images) = match st.tensor("obs.image") {
        Err(_) if st.tensor("obs.env_state").is_ok() => (0, vec![ssh[0], 0, 0, 3], Vec::new()),
        _ => {
            let rank = st.tensor("obs.image").map(|t| t.shape().len()).unwrap_or(4);
            let (ish, images) = get("obs.image", Dtype::U8, if rank == 5 { 5 } else { 4 })?;
            if ish.len() == 5 {
                (ish[1], vec![ish[0], ish[2], ish[3], ish[4]], images)
            } else {
                (1, ish, images)
            }
        }
    };
    if ish[3] != 3 || ssh[0] != ish[0] || (cameras == 0 && !images.is_empty()) {
        bail!("obs.image must be [S, H, W, 3] (or [S, cameras, H, W, 3]) and obs.state [S, state_dim] with the same S");
    }
    let (env_states, env_state_dim) = if st.tensor("obs.env_state").is_ok() {
        let (esh, e) = get("obs.env_state", Dtype::F32, 2)?;
        if esh[0] != ish[0] {
            bail!("obs.env_state must be [S, env_state_dim] with the frames' S");
        }
        (f32s(&e), esh[1])
    } else {
        (Vec::new(), 0)
    };
    let md: HashMap<String, String> = meta
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let ddim_steps = match md.get("ddim_steps") {
        Some(s) => Some(
            s.parse()
                .with_context(|| format!("metadata ddim_steps = {s:?} is not an integer"))?,
        ),
        None => None,
    };
    Ok(RolloutInputs {
        images,
        cameras,
        image_hw: (ish[1], ish[2]),
        states: f32s(&states),
        state_dim: ssh[1],
        env_states,
        env_state_dim,
        noise: f32s(&noise),
        chunks: nsh[0],
        steps: ish[0],
        ddim_steps,
    })
}

/// Runs the rollout on a loaded policy.
pub fn run(policy: &mut Policy<'_>, io: &RolloutInputs) -> Result<RolloutOutputs> {
    run_observed(policy, io, |_, _| {})
}

/// [`run`], calling `on_step(steps done, chunks computed)` after every step (progress).
pub fn run_observed(
    policy: &mut Policy<'_>,
    io: &RolloutInputs,
    mut on_step: impl FnMut(usize, usize),
) -> Result<RolloutOutputs> {
    let cfg = policy.config().clone();
    let steps_in_blob = policy.header().schedule.steps.len();
    if let Some(d) = io.ddim_steps {
        if d != steps_in_blob {
            bail!("inputs were made with ddim_steps = {d}, the blob samples with {steps_in_blob}: convert with --ddim-steps {d}");
        }
    }
    let (h, w) = (cfg.image.height as usize, cfg.image.width as usize);
    if cfg.n_cameras > 0 && io.image_hw != (h, w) {
        bail!(
            "obs.image frames are {:?}, the policy expects {h}x{w}",
            io.image_hw
        );
    }
    if io.cameras != cfg.n_cameras as usize {
        bail!(
            "obs.image holds {} camera(s) per step, the policy has {} ({})",
            io.cameras,
            cfg.n_cameras,
            policy.camera_keys().collect::<Vec<_>>().join(", ")
        );
    }
    if io.state_dim != cfg.state_dim as usize {
        bail!(
            "obs.state has {} values per step, the policy expects {}",
            io.state_dim,
            cfg.state_dim
        );
    }
    if io.env_state_dim != cfg.env_state_dim as usize {
        bail!(
            "obs.env_state has {} values per step, the policy expects {}",
            io.env_state_dim,
            cfg.env_state_dim
        );
    }
    let chunk_len = cfg.chunk_len();
    if io.noise.len() != io.chunks * chunk_len {
        bail!("noise must be [K, {}, {}]", cfg.horizon, cfg.action_dim);
    }
    let a = cfg.action_dim as usize;
    let frame = h * w * 3;
    let mut out = RolloutOutputs::default();
    let mut act = vec![0.0f32; a];
    policy.reset();
    for s in 0..io.steps {
        let due = policy.queued_actions() == 0;
        let noise = if due {
            if out.chunks >= io.chunks {
                bail!(
                    "step {s} needs chunk {} but the inputs hold only {} noise tensors",
                    out.chunks,
                    io.chunks
                );
            }
            Some(&io.noise[out.chunks * chunk_len..(out.chunks + 1) * chunk_len])
        } else {
            None
        };
        let nc = io.cameras;
        let frames: Vec<&[u8]> = (0..nc)
            .map(|c| &io.images[(s * nc + c) * frame..(s * nc + c + 1) * frame])
            .collect();
        let obs = Observation {
            images: &frames,
            state: &io.states[s * io.state_dim..(s + 1) * io.state_dim],
            env_state: &io.env_states[s * io.env_state_dim..(s + 1) * io.env_state_dim],
        };
        let info = policy
            .select_action(&obs, noise, &mut act)
            .map_err(|e| anyhow!("step {s}: {e}"))?;
        out.action.extend_from_slice(&act);
        out.frames_encoded += info.frames_encoded as usize;
        if info.chunk_computed {
            out.chunks += 1;
            out.chunk.extend_from_slice(policy.last_chunk());
            for o in 0..cfg.n_obs_steps as usize {
                out.features.extend_from_slice(policy.last_features(o));
            }
            out.global_cond.extend_from_slice(policy.last_global_cond());
        }
        on_step(s + 1, out.chunks);
    }
    Ok(out)
}

/// Writes the outputs as safetensors (`action`, `chunk`, `features`, `global_cond`).
pub fn write_outputs(
    path: &Path,
    cfg: &wrist_runtime::config::ModelConfig,
    steps: usize,
    o: &RolloutOutputs,
) -> Result<()> {
    let (a, hz, n_obs, f, g) = (
        cfg.action_dim as usize,
        cfg.horizon as usize,
        cfg.n_obs_steps as usize,
        cfg.image_feature_dim(),
        cfg.global_cond_dim(),
    );
    let k = o.chunks;
    let mut t = std::collections::BTreeMap::new();
    t.insert("action".to_string(), (vec![steps, a], o.action.clone()));
    t.insert("chunk".to_string(), (vec![k, hz, a], o.chunk.clone()));
    t.insert(
        "features".to_string(),
        (vec![k, n_obs, f], o.features.clone()),
    );
    t.insert(
        "global_cond".to_string(),
        (vec![k, g], o.global_cond.clone()),
    );
    let mut md = HashMap::new();
    md.insert("steps".to_string(), steps.to_string());
    md.insert("chunks".to_string(), k.to_string());
    crate::st_write::write_f32_safetensors(path, &t, Some(md))?;
    Ok(())
}
