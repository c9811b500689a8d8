//! The memory plan: where every buffer lives in the caller's arena. A pure function of the
//! model config; the converter runs the same function and stores the total in the header.
//!
//! ```text
//! [ frames: n_obs × H×W×3 u8 ][pad to 16]
//! [ f32 region:
//!     states    n_obs × state_dim      normalised state queue
//!     features  n_obs × feature_dim    encoder output cache, one per queue slot
//!     cond      global_cond_dim        global conditioning of the last chunk
//!     chunk     horizon × action_dim   normalised sample being denoised / last chunk
//!     model_out horizon × action_dim   UNet output of the current step
//!     noise     horizon × action_dim   the last chunk's initial noise
//!     actions   n_action_steps × A     normalised action queue
//!     work      max(encoder scratch, UNet scratch)   ]
//! ```
#![forbid(unsafe_code)]

use crate::config::{conv_out, trunk_sides, ModelConfig, LAYER_CHANNELS};

/// Encoder scratch, in f32 elements: `img`, `a`, then two buffers of `b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderPlan {
    /// Normalised, cropped CHW input.
    pub img: usize,
    /// Stem conv output (the largest activation).
    pub a: usize,
    /// Each of the two block buffers.
    pub b: usize,
}

impl EncoderPlan {
    /// Total elements.
    pub const fn total(&self) -> usize {
        self.img + self.a + 2 * self.b
    }
}

/// UNet scratch, in f32 elements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnetPlan {
    /// Mish([step embedding, global_cond]).
    pub cond: usize,
    /// FiLM output of one block.
    pub film: usize,
    /// im2col columns of the largest conv1d.
    pub col: usize,
    /// All kept skip activations.
    pub skips: usize,
    /// Each of the three rotating activation buffers.
    pub act: usize,
}

impl UnetPlan {
    /// Total elements.
    pub const fn total(&self) -> usize {
        self.cond + self.film + self.col + self.skips + 3 * self.act
    }
}

/// Offsets (in f32 elements from the start of the f32 region) and sizes of everything.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    /// Bytes of the u8 frame queue (before the f32 region, padded to 16).
    pub frame_bytes: usize,
    /// Bytes of one frame.
    pub frame_len: usize,
    /// State queue.
    pub states: usize,
    /// Feature cache.
    pub features: usize,
    /// Global conditioning.
    pub cond: usize,
    /// Denoised sample.
    pub chunk: usize,
    /// UNet output.
    pub model_out: usize,
    /// Initial noise.
    pub noise: usize,
    /// Action queue.
    pub actions: usize,
    /// Scratch.
    pub work: usize,
    /// f32 elements in all.
    pub f32_len: usize,
    /// Encoder scratch layout.
    pub encoder: EncoderPlan,
    /// UNet scratch layout.
    pub unet: UnetPlan,
    /// Arena bytes needed.
    pub total_bytes: usize,
}

/// Encoder scratch for `cfg`.
pub fn encoder_plan(cfg: &ModelConfig) -> EncoderPlan {
    let (eh, ew) = cfg.image.encoder_hw();
    let sh = trunk_sides(eh);
    let sw = trunk_sides(ew);
    let stem = 64 * sh[0] * sw[0];
    let mut blk = 0;
    for (i, &c) in LAYER_CHANNELS.iter().enumerate() {
        blk = blk.max(c * sh[i + 2] * sw[i + 2]);
    }
    // post-pool map, keypoint logits and the 2K keypoints also live in the block buffers
    let k = cfg.encoder.num_keypoints as usize;
    blk = blk
        .max(64 * sh[1] * sw[1])
        .max(k * sh[5] * sw[5])
        .max(2 * k);
    EncoderPlan {
        img: 3 * eh * ew,
        a: stem.max(blk),
        b: blk,
    }
}

/// UNet scratch for `cfg`.
pub fn unet_plan(cfg: &ModelConfig) -> UnetPlan {
    let u = &cfg.unet;
    let k = u.kernel_size as usize;
    let levels = u.down_dims.len();
    let a = cfg.action_dim as usize;
    let mut t = cfg.horizon as usize;
    let mut act = a * t;
    let mut col = 0usize;
    let mut skips = 0usize;
    let mut film = 0usize;
    let film_of = |c: usize| if u.film_scale { 2 * c } else { c };
    let block =
        |cin: usize, cout: usize, t: usize, act: &mut usize, col: &mut usize, film: &mut usize| {
            *act = (*act).max(cin * t).max(cout * t);
            *col = (*col).max(cin * k * t).max(cout * k * t).max(cin * t);
            *film = (*film).max(film_of(cout));
        };
    for l in 0..levels {
        let cin = if l == 0 {
            a
        } else {
            u.down_dims[l - 1] as usize
        };
        let c = u.down_dims[l] as usize;
        block(cin, c, t, &mut act, &mut col, &mut film);
        block(c, c, t, &mut act, &mut col, &mut film);
        if l > 0 {
            skips += c * t;
        }
        if l + 1 < levels {
            let to = conv_out(t, 3, 2, 1);
            col = col.max(c * 3 * to);
            t = to;
        }
    }
    let dl = u.down_dims[levels - 1] as usize;
    block(dl, dl, t, &mut act, &mut col, &mut film);
    for i in 0..levels.saturating_sub(1) {
        let dout = u.down_dims[levels - 2 - i] as usize;
        let din = u.down_dims[levels - 1 - i] as usize;
        block(2 * din, dout, t, &mut act, &mut col, &mut film);
        block(dout, dout, t, &mut act, &mut col, &mut film);
        t *= 2;
        act = act.max(dout * t);
    }
    let d0 = u.down_dims[0] as usize;
    block(d0, d0, t, &mut act, &mut col, &mut film);
    col = col.max(d0 * t);
    act = act.max(a * t);
    UnetPlan {
        cond: cfg.cond_dim(),
        film,
        col,
        skips,
        act,
    }
}

fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

/// The whole plan for `cfg` (which must have passed [`ModelConfig::validate`]).
pub fn plan(cfg: &ModelConfig) -> Plan {
    let n_obs = cfg.n_obs_steps as usize;
    let frame_len = cfg.image.frame_bytes();
    let frame_bytes = round_up(n_obs * frame_len, 16);
    let encoder = encoder_plan(cfg);
    let unet = unet_plan(cfg);
    let chunk_len = cfg.chunk_len();
    let mut off = 0usize;
    let mut take = |n: usize| {
        let o = off;
        off += round_up(n, 4);
        o
    };
    let states = take(n_obs * cfg.state_dim as usize);
    let features = take(n_obs * cfg.feature_dim());
    let cond = take(cfg.global_cond_dim());
    let chunk = take(chunk_len);
    let model_out = take(chunk_len);
    let noise = take(chunk_len);
    let actions = take(cfg.n_action_steps as usize * cfg.action_dim as usize);
    let work = take(encoder.total().max(unet.total()));
    let f32_len = off;
    Plan {
        frame_bytes,
        frame_len,
        states,
        features,
        cond,
        chunk,
        model_out,
        noise,
        actions,
        work,
        f32_len,
        encoder,
        unet,
        total_bytes: frame_bytes + 4 * f32_len,
    }
}
