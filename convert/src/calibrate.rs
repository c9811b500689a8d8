//! Calibration for data-aware i8 rounding (`wrist convert --weights i8 --calibrate <frames>`).
//!
//! The converter first writes the f32 blob, loads it in the runtime and drives a closed rollout
//! over the calibration frames (states from the file, initial noise from the runtime's own
//! generator, seed [`NOISE_SEED`]), with the kernels' probe ([`wrist_runtime::kernels::probe`])
//! installed. Every conv and linear call reports its input; for each layer weight this module
//! accumulates H = Σ x·xᵀ over every output position, where x is the layer's input window in
//! the weight's own reduction order (ci, ky, kx as PyTorch flattens a row; (ci, κ) for a
//! ConvTranspose1d). H is kept block-diagonal: blocks of [`BLOCK`] consecutive reduction
//! indices, so memory and time grow linearly with the reduction length (the full Push-T UNet
//! has rows of 20,480). [`crate::quant::quantise_i8_gptq`] then rounds each row with these
//! statistics.
//!
//! The calibration frames should look like what the camera sees (e.g. frames of other
//! episodes); they should not be the frames a test then measures on. Frames of another size are
//! resized (bilinear) to the policy's input.

use crate::aligned::AlignedBytes;
use crate::hessian::Accumulator;
pub use crate::hessian::{block_len, logical_index, Hessian, BLOCK};
use crate::progress::Progress;
use crate::rollout::{self, RolloutInputs};
use anyhow::{anyhow, bail, Context, Result};
use safetensors::{Dtype, SafeTensors};
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::Path;
use std::rc::Rc;
use wrist_runtime::blob::Blob;
use wrist_runtime::kernels::gemm::Call;
use wrist_runtime::kernels::probe;
use wrist_runtime::layout::LANES;
use wrist_runtime::policy::bind_model;
use wrist_runtime::rng::NoiseRng;
use wrist_runtime::weights::{packed_index, BlobSource, TensorSource, Weights};
use wrist_runtime::Policy;

/// Seed of the calibration rollout's initial noise.
pub const NOISE_SEED: u64 = 0xCA11_B0A7;

/// Calibration frames: S observations of N camera frames each (H × W × 3 u8; N may be 0), S raw
/// states and, where the source has them, S raw environment states.
///
/// A policy with several cameras takes frames with one camera on every camera, or frames with
/// as many cameras as it has: matched by key where `keys` names them (a dataset's
/// `observation.images.<name>`), else in order.
#[derive(Clone, Debug)]
pub struct Frames {
    /// S × N × H × W × 3.
    pub images: Vec<u8>,
    /// N, frames per observation (cameras).
    pub views: usize,
    /// The N camera keys, or empty where the source does not name them.
    pub keys: Vec<String>,
    /// (H, W).
    pub hw: (usize, usize),
    /// S × state_dim.
    pub states: Vec<f32>,
    /// state_dim.
    pub state_dim: usize,
    /// S × env_state_dim (empty where the source has no environment state).
    pub env_states: Vec<f32>,
    /// env_state_dim (0 where the source has none).
    pub env_state_dim: usize,
}

impl Frames {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.states.len() / self.state_dim.max(1)
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Reads `obs.image` [S, H, W, 3] (or [S, N, H, W, 3], N cameras in the policy's order) u8,
/// `obs.state` [S, d] f32 and `obs.env_state` [S, e] f32 where present from a safetensors file
/// (a golden `io.safetensors` qualifies; other tensors are ignored). `obs.image` may be left out
/// where `obs.env_state` is there (for a policy without a camera).
pub fn read_frames(path: &Path) -> Result<Frames> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let state = st
        .tensor("obs.state")
        .map_err(|_| anyhow!("{}: missing tensor `obs.state`", path.display()))?;
    let ssh = state.shape();
    if state.dtype() != Dtype::F32 || ssh.len() != 2 || ssh[0] == 0 {
        bail!(
            "{}: calibration needs obs.state F32 [S, d] with S > 0 (found {:?} {ssh:?})",
            path.display(),
            state.dtype()
        );
    }
    let (env_states, env_state_dim) = match st.tensor("obs.env_state") {
        Ok(e) => {
            let esh = e.shape();
            if e.dtype() != Dtype::F32 || esh.len() != 2 || esh[0] != ssh[0] {
                bail!(
                    "{}: obs.env_state must be F32 [S, e] with obs.state's S (found {:?} {esh:?})",
                    path.display(),
                    e.dtype()
                );
            }
            (rollout::f32s(e.data()), esh[1])
        }
        Err(_) => (Vec::new(), 0),
    };
    let (images, ish) = match st.tensor("obs.image") {
        Ok(img) => {
            let ish = img.shape();
            // [S, H, W, 3] is one camera: [S, 1, H, W, 3]
            let ish: Vec<usize> = if ish.len() == 4 {
                [&ish[..1], &[1], &ish[1..]].concat()
            } else {
                ish.to_vec()
            };
            if img.dtype() != Dtype::U8
                || ish.len() != 5
                || ish[4] != 3
                || ish[1] == 0
                || ish[0] != ssh[0]
            {
                bail!(
                    "{}: calibration needs obs.image U8 [S, H, W, 3] or [S, N, H, W, 3] with obs.state's S (found {:?} {ish:?}, obs.state {ssh:?})",
                    path.display(),
                    img.dtype(),
                );
            }
            (img.data().to_vec(), ish)
        }
        Err(_) if env_state_dim > 0 => (Vec::new(), vec![ssh[0], 0, 0, 0, 3]),
        Err(_) => bail!(
            "{}: missing tensor `obs.image` (only frames with `obs.env_state` may leave it out)",
            path.display()
        ),
    };
    Ok(Frames {
        images,
        views: ish[1],
        keys: Vec::new(),
        hw: (ish[2], ish[3]),
        states: rollout::f32s(state.data()),
        state_dim: ssh[1],
        env_states,
        env_state_dim,
    })
}

/// Every how many dataset frames `--calibrate <dataset folder>` takes one (frames 0, 4, 8, … in
/// dataset order: at 10 fps one frame every 0.4 s, across episodes).
pub const DATASET_EVERY: usize = 4;
/// At most this many frames are taken from a dataset (what `tests/fixtures/calib` holds).
pub const DATASET_LIMIT: usize = 64;

/// Reads calibration frames from a LeRobot v3.0 dataset folder ([`crate::dataset`]): every
/// `every`-th frame, at most `limit`, of its cameras (`observation.image`, or every
/// `observation.images.*`, keys kept to match the policy's), `observation.state` and
/// `observation.environment_state` where the dataset has one (a dataset without a camera must
/// have it). Errors are [`crate::dataset::DatasetError`]s.
pub fn read_dataset(root: &Path, every: usize, limit: usize) -> Result<Frames> {
    let ds = crate::dataset::Dataset::open(root)?;
    let env = ds.has_env_state();
    let cams = match ds.camera_keys() {
        Ok(c) => c,
        Err(_) if env => Vec::new(),
        Err(e) => return Err(e.into()),
    };
    let s = ds.sample(&cams, env, every, limit)?;
    Ok(Frames {
        images: s.images,
        views: s.cameras.len(),
        keys: s.cameras,
        hw: s.hw,
        states: s.states,
        state_dim: s.state_dim,
        env_states: s.env_states,
        env_state_dim: s.env_state_dim,
    })
}

/// `--calibrate <path>`: a dataset folder ([`read_dataset`] with [`DATASET_EVERY`] and
/// [`DATASET_LIMIT`]) or a safetensors file ([`read_frames`]).
pub fn read_calibration(path: &Path) -> Result<Frames> {
    if path.is_dir() {
        read_dataset(path, DATASET_EVERY, DATASET_LIMIT)
    } else {
        read_frames(path)
    }
}

/// For each of the policy's cameras (keys `policy_keys`), the index of the calibration view it
/// sees: view 0 for every camera where the frames have one camera; the view with the camera's
/// key where the frames name as many cameras as the policy has, else the view in that position.
pub fn camera_order<S: AsRef<str>>(frames: &Frames, policy_keys: &[S]) -> Result<Vec<usize>> {
    let nc = policy_keys.len();
    if frames.views == 1 {
        return Ok(vec![0; nc]);
    }
    if frames.views != nc {
        bail!(
            "calibration frames have {} cameras per observation, the policy has {nc} ({})",
            frames.views,
            policy_keys
                .iter()
                .map(|k| k.as_ref())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if frames.keys.is_empty() {
        return Ok((0..nc).collect());
    }
    policy_keys
        .iter()
        .map(|k| {
            frames
                .keys
                .iter()
                .position(|f| f == k.as_ref())
                .ok_or_else(|| {
                    anyhow!(
                        "the calibration frames have no camera `{}` (they have {})",
                        k.as_ref(),
                        frames.keys.join(", ")
                    )
                })
        })
        .collect()
}

/// Bilinear resize of HWC u8 frames (pixel centres aligned, edges clamped).
pub fn resize(images: &[u8], from: (usize, usize), to: (usize, usize)) -> Vec<u8> {
    let (h, w) = from;
    let (th, tw) = to;
    let n = images.len() / (h * w * 3);
    let mut out = vec![0u8; n * th * tw * 3];
    let src_coord = |o: usize, len_out: usize, len_in: usize| -> (usize, usize, f32) {
        let c = ((o as f32 + 0.5) * len_in as f32 / len_out as f32 - 0.5).max(0.0);
        let i0 = (c.floor() as usize).min(len_in - 1);
        let i1 = (i0 + 1).min(len_in - 1);
        (i0, i1, c - i0 as f32)
    };
    for f in 0..n {
        let src = &images[f * h * w * 3..(f + 1) * h * w * 3];
        let dst = &mut out[f * th * tw * 3..(f + 1) * th * tw * 3];
        for y in 0..th {
            let (y0, y1, fy) = src_coord(y, th, h);
            for x in 0..tw {
                let (x0, x1, fx) = src_coord(x, tw, w);
                for c in 0..3 {
                    let p = |yy: usize, xx: usize| src[(yy * w + xx) * 3 + c] as f32;
                    let top = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                    let bot = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                    dst[(y * tw + x) * 3 + c] = (top * (1.0 - fy) + bot * fy).round() as u8;
                }
            }
        }
    }
    out
}

/// Per-layer statistics of a calibration run.
#[derive(Clone, Debug, Default)]
pub struct Calibration {
    /// By weight name (as the runtime binds it, e.g. `unet.final_conv.1.weight`).
    pub hessians: HashMap<String, Hessian>,
    /// Frames the rollout ran on.
    pub frames: usize,
    /// Chunks it denoised.
    pub chunks: usize,
}

struct Layer {
    name: String,
    /// Reduction offset within a panel (packed order) → logical reduction index.
    to_logical: Vec<usize>,
    hess: Accumulator,
}

/// Records the weights' addresses while binding the blob (the runtime binds the same bytes in
/// place, so a kernel call's weight slice starts at one of these addresses).
struct Recorder<'a> {
    inner: BlobSource<'a>,
    layers: Vec<(usize, String, Vec<usize>, usize)>,
}

impl<'a> TensorSource<'a> for Recorder<'a> {
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<&'a [f32], wrist_runtime::Error> {
        self.inner.take(name, shape)
    }
    fn take_weights(
        &mut self,
        name: &str,
        shape: &[usize],
        axis: usize,
    ) -> Result<Weights<'a>, wrist_runtime::Error> {
        let w = self.inner.take_weights(name, shape, axis)?;
        if let Weights::F32(s) = w {
            self.layers
                .push((s.as_ptr() as usize, name.to_string(), shape.to_vec(), axis));
        }
        Ok(w)
    }
}

/// Runs the f32 `blob` over `frames` with the probe installed and returns each layer's H.
pub fn collect(blob: &[u8], frames: &Frames) -> Result<Calibration> {
    collect_with_progress(blob, frames, Progress::Hidden)
}

/// [`collect`], with a progress bar over the calibration frames (and the chunks denoised).
pub fn collect_with_progress(
    blob: &[u8],
    frames: &Frames,
    progress: Progress,
) -> Result<Calibration> {
    let aligned = AlignedBytes::from_slice(blob);
    let parsed = Blob::parse(aligned.as_slice()).map_err(|e| anyhow!("calibration blob: {e}"))?;
    let cfg = parsed.header.model.clone();
    let mut rec = Recorder {
        inner: BlobSource::new(&parsed),
        layers: Vec::new(),
    };
    bind_model(&mut rec, &cfg, parsed.header.schedule.steps.len())
        .map_err(|e| anyhow!("calibration blob: {e}"))?;
    let mut layers: HashMap<usize, Layer> = HashMap::new();
    for (ptr, name, shape, axis) in rec.layers {
        let rows = shape[axis];
        let r = shape.iter().product::<usize>() / rows;
        let mut to_logical = vec![usize::MAX; r];
        for (k, slot) in (0..r).map(|k| {
            let p = packed_index(&shape, axis, logical_index(&shape, axis, 0, k))
                .expect("the runtime bound this layout");
            (k, p / LANES)
        }) {
            to_logical[slot] = k;
        }
        layers.insert(
            ptr,
            Layer {
                name,
                to_logical,
                hess: Accumulator::new(r),
            },
        );
    }

    let (h, w) = (cfg.image.height as usize, cfg.image.width as usize);
    if frames.state_dim != cfg.state_dim as usize {
        bail!(
            "calibration frames have {} state values per step, the policy expects {}",
            frames.state_dim,
            cfg.state_dim
        );
    }
    if cfg.env_state_dim as usize != frames.env_state_dim && cfg.env_state_dim > 0 {
        bail!(
            "calibration frames carry {} environment-state values per step, the policy expects {} (a dataset's `observation.environment_state`, or `obs.env_state` in a safetensors file)",
            frames.env_state_dim,
            cfg.env_state_dim
        );
    }
    let nc = cfg.n_cameras as usize;
    let order = camera_order(frames, &parsed.header.cameras)?;
    let images = if nc == 0 {
        Vec::new()
    } else if frames.hw == (h, w) {
        frames.images.clone()
    } else {
        resize(&frames.images, frames.hw, (h, w))
    };
    let steps = frames.len();
    let chunk_len = cfg.chunk_len();
    let mut noise = vec![0.0f32; steps * chunk_len];
    NoiseRng::new(NOISE_SEED).fill_normal(&mut noise);
    // each step's frames in the policy's camera order (one camera: seen by every camera)
    let fl = h * w * 3;
    let images: Vec<u8> = images
        .chunks_exact((fl * frames.views).max(1))
        .flat_map(|step| order.iter().flat_map(move |&v| &step[v * fl..(v + 1) * fl]))
        .copied()
        .collect();
    let io = RolloutInputs {
        images,
        cameras: nc,
        image_hw: (h, w),
        states: frames.states.clone(),
        state_dim: frames.state_dim,
        // (frames with an environment state calibrate a policy without one too: unused)
        env_states: if cfg.env_state_dim > 0 {
            frames.env_states.clone()
        } else {
            Vec::new()
        },
        env_state_dim: cfg.env_state_dim as usize,
        noise,
        chunks: steps,
        steps,
        ddim_steps: None,
    };

    let layers = Rc::new(RefCell::new(layers));
    let failed: Rc<RefCell<Option<String>>> = Rc::default();
    {
        let (layers, failed) = (layers.clone(), failed.clone());
        probe::set_hook(Some(Box::new(move |c: &Call<'_>| {
            let Weights::F32(ws) = c.w else { return };
            let mut ls = layers.borrow_mut();
            match ls.get_mut(&(ws.as_ptr() as usize)) {
                Some(l) => accumulate(l, c),
                None => {
                    failed
                        .borrow_mut()
                        .get_or_insert_with(|| "a kernel call with unbound weights".into());
                }
            }
        })));
    }
    let need = Policy::arena_bytes(aligned.as_slice()).map_err(|e| anyhow!("{e}"))?;
    let mut arena = AlignedBytes::zeroed(need);
    let run = Policy::new(aligned.as_slice(), arena.as_mut_slice())
        .map_err(|e| anyhow!("calibration blob: {e}"))
        .and_then(|mut p| {
            let bar = progress.bar(steps as u64, "calibration frames (0 chunks)");
            let mut shown = 0;
            let out = rollout::run_observed(&mut p, &io, |done, chunks| {
                if chunks != shown {
                    shown = chunks;
                    bar.set_message(format!("calibration frames ({chunks} chunks)"));
                }
                bar.set_position(done as u64);
            });
            bar.finish_and_clear();
            out
        });
    probe::set_hook(None);
    let out = run?;
    if let Some(f) = failed.borrow().as_ref() {
        bail!("calibration: {f}");
    }
    let layers = Rc::try_unwrap(layers)
        .map_err(|_| anyhow!("calibration hook still referenced"))?
        .into_inner();
    let mut hessians = HashMap::new();
    for (_, l) in layers {
        hessians.insert(l.name, l.hess.finish());
    }
    Ok(Calibration {
        hessians,
        frames: steps,
        chunks: out.chunks,
    })
}

/// Adds one call's input windows (every output position) to the layer's H.
fn accumulate(l: &mut Layer, c: &Call<'_>) {
    let g = c.g;
    let n = g.ho * g.wo;
    let taps = g.kh * g.kw;
    let base = c.wbase / LANES;
    let to_logical = &l.to_logical;
    // column `col + j` = the window of output position j in logical reduction order
    l.hess.add_with(n, |xt, stride, col| {
        for ci in 0..g.cin {
            for ky in 0..g.kh {
                for kx in 0..g.kw {
                    let k = to_logical[base + ci * taps + ky * g.kw + kx];
                    let row = &mut xt[k * stride + col..][..n];
                    for oy in 0..g.ho {
                        let iy = (oy * g.stride + ky) as isize - g.pad_h as isize;
                        if iy < 0 || iy >= g.h as isize {
                            continue;
                        }
                        for ox in 0..g.wo {
                            let ix = (ox * g.stride + kx) as isize - g.pad_w as isize;
                            if ix < 0 || ix >= g.w as isize {
                                continue;
                            }
                            row[oy * g.wo + ox] =
                                c.x[(ci * g.h + iy as usize) * g.w + ix as usize] as f64;
                        }
                    }
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_constant_frames_and_sizes() {
        let img = vec![77u8; 2 * 4 * 6 * 3];
        let out = resize(&img, (4, 6), (3, 9));
        assert_eq!(out.len(), 2 * 3 * 9 * 3);
        assert!(out.iter().all(|&v| v == 77));
        // a horizontal ramp stays monotone
        let ramp: Vec<u8> = (0..4 * 6).flat_map(|i| [(i % 6) as u8 * 40; 3]).collect();
        let out = resize(&ramp, (4, 6), (4, 12));
        let row: Vec<u8> = (0..12).map(|x| out[x * 3]).collect();
        assert!(row.windows(2).all(|p| p[0] <= p[1]), "{row:?}");
        assert_eq!((row[0], row[11]), (0, 200));
    }
}
