//! The model configuration carried in the blob header: everything inference needs, taken by the
//! converter from the checkpoint's `config.json` and processor files, nothing from defaults.
#![forbid(unsafe_code)]

use heapless::Vec;
use serde::{Deserialize, Serialize};

/// Most UNet levels (`len(down_dims)`) supported.
pub const MAX_LEVELS: usize = 4;
/// Largest state or action dimension supported.
pub const MAX_VEC_DIM: usize = 32;
/// Most DDIM steps a blob may carry.
pub const MAX_DDIM_STEPS: usize = 128;
/// Most observation steps (`n_obs_steps`).
pub const MAX_OBS_STEPS: usize = 8;
/// Image channels (the ResNet stem takes RGB).
pub const IMAGE_CHANNELS: usize = 3;
/// Largest image side accepted, in pixels.
pub const MAX_IMAGE_SIDE: usize = 1024;
/// Largest channel count anywhere in the UNet.
pub const MAX_UNET_CHANNELS: usize = 8192;
/// Largest horizon.
pub const MAX_HORIZON: usize = 1024;
/// Most cameras (`observation.images.<name>` inputs).
pub const MAX_CAMERAS: usize = 4;
/// Largest SpatialSoftmax keypoint count.
pub const MAX_KEYPOINTS: usize = 512;

/// The torchvision ResNet of the trunk (LeRobot `vision_backbone`), children up to `layer4`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Backbone {
    /// BasicBlocks, layers of [2, 2, 2, 2].
    ResNet18,
    /// BasicBlocks, layers of [3, 4, 6, 3].
    ResNet34,
    /// Bottlenecks (expansion 4), layers of [3, 4, 6, 3].
    ResNet50,
    /// Bottlenecks, layers of [3, 4, 23, 3].
    ResNet101,
    /// Bottlenecks, layers of [3, 8, 36, 3].
    ResNet152,
}

/// Most residual blocks a trunk has (ResNet152: 3 + 8 + 36 + 3).
pub const MAX_BLOCKS: usize = 50;

// Every backbone's blocks fit the capacity (checked at compile time).
const _: () = {
    let mut i = 0;
    while i < Backbone::ALL.len() {
        assert!(Backbone::ALL[i].blocks() <= MAX_BLOCKS);
        i += 1;
    }
};

impl Backbone {
    /// Every backbone, shallowest first.
    pub const ALL: [Backbone; 5] = [
        Backbone::ResNet18,
        Backbone::ResNet34,
        Backbone::ResNet50,
        Backbone::ResNet101,
        Backbone::ResNet152,
    ];
    /// Blocks in each of layers 1..4.
    pub const fn layers(self) -> [usize; 4] {
        match self {
            Backbone::ResNet18 => [2, 2, 2, 2],
            Backbone::ResNet34 | Backbone::ResNet50 => [3, 4, 6, 3],
            Backbone::ResNet101 => [3, 4, 23, 3],
            Backbone::ResNet152 => [3, 8, 36, 3],
        }
    }
    /// Blocks in all (at most [`MAX_BLOCKS`]).
    pub const fn blocks(self) -> usize {
        let l = self.layers();
        l[0] + l[1] + l[2] + l[3]
    }
    /// Whether the blocks are Bottlenecks (1×1, 3×3, 1×1; expansion 4) rather than
    /// BasicBlocks (3×3, 3×3).
    pub const fn bottleneck(self) -> bool {
        matches!(
            self,
            Backbone::ResNet50 | Backbone::ResNet101 | Backbone::ResNet152
        )
    }
    /// Output channels of a block of layer `layer` (0-based): [`LAYER_CHANNELS`] times the
    /// expansion (1, or 4 for Bottlenecks).
    pub const fn layer_out(self, layer: usize) -> usize {
        LAYER_CHANNELS[layer] * if self.bottleneck() { 4 } else { 1 }
    }
    /// Channels of the trunk's output map (the SpatialSoftmax input): 512 or 2048.
    pub const fn out_channels(self) -> usize {
        self.layer_out(3)
    }
    /// Whether block `block` of layer `layer` (0-based) has a downsample projection of its
    /// identity: the first block of layers 2–4, and of layer 1 too for Bottlenecks (64 → 256).
    pub const fn has_downsample(self, layer: usize, block: usize) -> bool {
        block == 0 && (layer > 0 || self.bottleneck())
    }
    /// Stride of block `block` of layer `layer`: 2 for the first block of layers 2–4 (on the
    /// BasicBlock's conv1, the Bottleneck's 3×3 conv2, and the downsample), else 1.
    pub const fn stride(layer: usize, block: usize) -> usize {
        if block == 0 && layer > 0 {
            2
        } else {
            1
        }
    }
    /// torchvision's name (`resnet18`, …).
    pub const fn name(self) -> &'static str {
        match self {
            Backbone::ResNet18 => "resnet18",
            Backbone::ResNet34 => "resnet34",
            Backbone::ResNet50 => "resnet50",
            Backbone::ResNet101 => "resnet101",
            Backbone::ResNet152 => "resnet152",
        }
    }
    /// The backbone torchvision calls `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }
}

/// How the ResNet trunk normalises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BackboneNorm {
    /// GroupNorm(C/16, C) after each conv, with affine weights (LeRobot `use_group_norm`).
    GroupNorm,
    /// Eval-mode BatchNorm folded into each conv at conversion (the conv gains a bias).
    FoldedBatchNorm,
}

/// What the UNet predicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PredictionType {
    /// The noise ε.
    Epsilon,
    /// The clean sample x₀.
    Sample,
    /// The velocity v = √ᾱ·ε − √(1−ᾱ)·x₀ (diffusers' `v_prediction`). Added last, so the
    /// encoded indices of the others are unchanged.
    VPrediction,
}

/// A feature's normalisation (LeRobot 0.4+ `NormalizerProcessorStep` formulas).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Norm {
    /// Passed through unchanged.
    Identity,
    /// x' = (x − mean)/(std + eps).
    MeanStd {
        /// Per-element (per-channel for images) mean.
        mean: Vec<f32, MAX_VEC_DIM>,
        /// Per-element standard deviation.
        std: Vec<f32, MAX_VEC_DIM>,
        /// eps (LeRobot: 1e-8).
        eps: f32,
    },
    /// x' = 2(x − min)/d − 1, d = max − min (or eps where d == 0).
    MinMax {
        /// Per-element minimum.
        min: Vec<f32, MAX_VEC_DIM>,
        /// Per-element maximum.
        max: Vec<f32, MAX_VEC_DIM>,
        /// eps (LeRobot: 1e-8).
        eps: f32,
    },
    /// LeRobot QUANTILES: x' = 2(x − q01)/d − 1, d = q99 − q01 (or eps where d == 0). Added
    /// after the others, so their encoded indices are unchanged.
    Quantiles {
        /// Per-element 1st percentile.
        q01: Vec<f32, MAX_VEC_DIM>,
        /// Per-element 99th percentile.
        q99: Vec<f32, MAX_VEC_DIM>,
        /// eps (LeRobot: 1e-8).
        eps: f32,
    },
    /// LeRobot QUANTILE10: x' = 2(x − q10)/d − 1, d = q90 − q10 (or eps where d == 0).
    Quantile10 {
        /// Per-element 10th percentile.
        q10: Vec<f32, MAX_VEC_DIM>,
        /// Per-element 90th percentile.
        q90: Vec<f32, MAX_VEC_DIM>,
        /// eps (LeRobot: 1e-8).
        eps: f32,
    },
}

impl Norm {
    /// Number of elements the statistics cover (`None` for identity).
    pub fn stats_len(&self) -> Option<usize> {
        match self {
            Norm::Identity => None,
            Norm::MeanStd { mean, .. } => Some(mean.len()),
            Norm::MinMax { min, .. } => Some(min.len()),
            Norm::Quantiles { q01, .. } => Some(q01.len()),
            Norm::Quantile10 { q10, .. } => Some(q10.len()),
        }
    }
}

/// Largest downscale factor of a resize (frame side ÷ resized side): it bounds the taps of the
/// antialiased filter ([`MAX_RESIZE_TAPS`]).
pub const MAX_RESIZE_FACTOR: usize = 16;
/// Most taps of one output pixel of the resize filter: 2·⌈factor⌉ + 2.
pub const MAX_RESIZE_TAPS: usize = 2 * MAX_RESIZE_FACTOR + 2;

/// Image input, its resize and its crop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ImageConfig {
    /// Frame height in pixels (frames come as u8 HWC RGB).
    pub height: u16,
    /// Frame width in pixels.
    pub width: u16,
    /// Resize (height, width) before the crop (LeRobot `resize_shape`: torchvision `Resize`,
    /// bilinear with antialiasing), or none.
    pub resize: Option<(u16, u16)>,
    /// Centre crop (height, width) applied at eval (of the resized frame), or none.
    pub crop: Option<(u16, u16)>,
}

impl ImageConfig {
    /// The image config of a model without a camera (`n_cameras` 0: LeRobot's
    /// `observation.environment_state` with no `VISUAL` feature). No frame is read and no
    /// encoder runs; the converter stores this value so that such blobs are canonical, and
    /// [`ModelConfig::validate`] requires it.
    pub const NO_CAMERA: ImageConfig = ImageConfig {
        height: 4,
        width: 4,
        resize: None,
        crop: None,
    };

    /// The (height, width) of the frame after the resize (the frame's own without one).
    pub fn resized_hw(&self) -> (usize, usize) {
        match self.resize {
            Some((h, w)) => (h as usize, w as usize),
            None => (self.height as usize, self.width as usize),
        }
    }
    /// The (height, width) the encoder sees.
    pub fn encoder_hw(&self) -> (usize, usize) {
        match self.crop {
            Some((h, w)) => (h as usize, w as usize),
            None => self.resized_hw(),
        }
    }
    /// Top-left corner of torchvision's `CenterCrop` in the resized frame:
    /// `int(round((H - h) / 2))`, with Python's round-half-to-even.
    pub fn crop_origin(&self) -> (usize, usize) {
        let (h, w) = self.encoder_hw();
        let (rh, rw) = self.resized_hw();
        (
            round_half_even_half(rh.saturating_sub(h)),
            round_half_even_half(rw.saturating_sub(w)),
        )
    }
    /// Bytes of one u8 HWC frame.
    pub fn frame_bytes(&self) -> usize {
        self.height as usize * self.width as usize * IMAGE_CHANNELS
    }
}

/// round(d / 2) with ties to even, for a non-negative integer d.
fn round_half_even_half(d: usize) -> usize {
    let q = d / 2;
    if d % 2 == 1 && q % 2 == 1 {
        q + 1
    } else {
        q
    }
}

/// The vision encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EncoderConfig {
    /// Trunk normalisation.
    pub norm: BackboneNorm,
    /// SpatialSoftmax keypoints K (feature dimension 2K).
    pub num_keypoints: u16,
    /// Whether the checkpoint had one encoder per camera (key layout `rgb_encoder.<i>.`).
    pub separate_per_camera: bool,
    /// Trunk layers (bit l for layer l + 1) whose 3×3 stride-1 convolutions are stored as
    /// Winograd F(4×4, 3×3) weights (`<conv>.winograd`, logical shape (36·cout, cin)) and run
    /// through [`crate::kernels::conv3x3_winograd`]; the other convolutions keep their
    /// `<conv>.weight`. `wrist convert` writes [`DEFAULT_WINOGRAD_LAYERS`] unless told otherwise.
    pub winograd_layers: u8,
    /// The trunk (LeRobot `vision_backbone`). Added in blob format 6.
    pub backbone: Backbone,
}

/// Layers 1 and 2 (21×21 and 11×11 maps for an 84×84 crop): there F(4×4, 3×3) does 3.1–3.4×
/// fewer multiplies than the direct convolution. On layer 3's 6×6 and layer 4's 3×3 maps it
/// saves less (2.25×) while its weights are 4× larger and come from beyond the L2 cache.
pub const DEFAULT_WINOGRAD_LAYERS: u8 = 0b0011;

impl EncoderConfig {
    /// Whether the convolution `conv` (1, 2 or 3) of block `block` of trunk layer `layer`
    /// (0-based) runs through Winograd: a 3×3 stride-1 conv (either conv of a BasicBlock but
    /// a strided conv1; a Bottleneck's conv2 unless strided) of a layer in
    /// [`EncoderConfig::winograd_layers`].
    pub const fn winograd(&self, layer: usize, block: usize, conv: usize) -> bool {
        let stride1 = Backbone::stride(layer, block) == 1;
        let eligible = if self.backbone.bottleneck() {
            conv == 2 && stride1
        } else {
            conv == 2 || (conv == 1 && stride1)
        };
        layer < 4 && eligible && (self.winograd_layers >> layer) & 1 == 1
    }
}

/// The ConditionalUnet1D.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Channels per level.
    pub down_dims: Vec<u32, MAX_LEVELS>,
    /// Conv1d kernel size (odd).
    pub kernel_size: u16,
    /// GroupNorm groups in the residual blocks (the final block always uses 8).
    pub n_groups: u16,
    /// Diffusion step embedding size.
    pub step_embed_dim: u16,
    /// FiLM with scale and bias (true) or bias only (false).
    pub film_scale: bool,
}

/// Everything about the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Observation steps fed to the model.
    pub n_obs_steps: u16,
    /// Length of the denoised action sequence.
    pub horizon: u16,
    /// Actions executed per chunk.
    pub n_action_steps: u16,
    /// Robot state dimension.
    pub state_dim: u16,
    /// Action dimension.
    pub action_dim: u16,
    /// Camera frame (every camera's: LeRobot requires one shape for all).
    pub image: ImageConfig,
    /// Vision encoder.
    pub encoder: EncoderConfig,
    /// Denoiser.
    pub unet: UnetConfig,
    /// Model output type.
    pub prediction: PredictionType,
    /// `clip_sample_range` when clip_sample is on.
    pub clip_sample: Option<f32>,
    /// Environment state dimension (`observation.environment_state`, an ENV feature), 0 when
    /// the checkpoint has none. Added last (blob format 5).
    pub env_state_dim: u16,
    /// Cameras, 0..=[`MAX_CAMERAS`], in LeRobot's order (the config's `input_features` order);
    /// each observation carries one frame per camera in this order. With
    /// `encoder.separate_per_camera` each has its own encoder weights, otherwise one encoder
    /// runs on every camera's frame. 0 only with an environment state (LeRobot requires an
    /// image or an environment state): then the model has no encoder, global_cond is
    /// `[state, env_state]` per step, and `image` is [`ImageConfig::NO_CAMERA`].
    pub n_cameras: u8,
}

/// GroupNorm groups the trunk uses for `c` channels (BatchNorm(C) → GroupNorm(C/16, C)).
pub const fn backbone_groups(c: usize) -> usize {
    c / 16
}

/// Output side of a conv/pool: ⌊(n + 2p − k)/s⌋ + 1.
pub const fn conv_out(n: usize, k: usize, s: usize, p: usize) -> usize {
    (n + 2 * p - k) / s + 1
}

/// Spatial sizes through the trunk for an input side `n`: (conv1, maxpool, layer1..4).
pub const fn trunk_sides(n: usize) -> [usize; 6] {
    let c1 = conv_out(n, 7, 2, STEM_PAD);
    let mp = conv_out(c1, 3, 2, 1);
    let l2 = conv_out(mp, 3, 2, 1);
    let l3 = conv_out(l2, 3, 2, 1);
    let l4 = conv_out(l3, 3, 2, 1);
    [c1, mp, mp, l2, l3, l4]
}

/// Zero padding of the trunk's 7×7 stride-2 stem conv.
pub const STEM_PAD: usize = 3;

/// Channels of the trunk's layers 1..4: a BasicBlock's output, a Bottleneck's width (its
/// output is 4× that, [`Backbone::layer_out`]).
pub const LAYER_CHANNELS: [usize; 4] = [64, 128, 256, 512];

impl ModelConfig {
    /// Whether the model has a vision encoder (at least one camera).
    pub fn has_cameras(&self) -> bool {
        self.n_cameras > 0
    }
    /// Feature dimension per camera (2K).
    pub fn feature_dim(&self) -> usize {
        2 * self.encoder.num_keypoints as usize
    }
    /// Image features of one observation step: every camera's, in camera order.
    pub fn image_feature_dim(&self) -> usize {
        self.n_cameras as usize * self.feature_dim()
    }
    /// Size of one obs step's conditioning: state + image features (camera by camera) +
    /// environment state (LeRobot's order within a step).
    pub fn obs_cond_dim(&self) -> usize {
        self.state_dim as usize + self.image_feature_dim() + self.env_state_dim as usize
    }
    /// Normalised low-dimensional values kept per observation slot: state, then environment
    /// state.
    pub fn low_dim(&self) -> usize {
        self.state_dim as usize + self.env_state_dim as usize
    }
    /// global_cond size: n_obs · (state + features + environment state).
    pub fn global_cond_dim(&self) -> usize {
        self.n_obs_steps as usize * self.obs_cond_dim()
    }
    /// FiLM input size: step embedding + global_cond.
    pub fn cond_dim(&self) -> usize {
        self.unet.step_embed_dim as usize + self.global_cond_dim()
    }
    /// Trunk output (height, width).
    pub fn feature_map_hw(&self) -> (usize, usize) {
        let (h, w) = self.image.encoder_hw();
        (trunk_sides(h)[5], trunk_sides(w)[5])
    }
    /// Elements of one normalised chunk (horizon × action_dim).
    pub fn chunk_len(&self) -> usize {
        self.horizon as usize * self.action_dim as usize
    }

    /// Checks every field for the limits the runtime supports and the relations LeRobot's config
    /// enforces. Returns the name of the first offending field and why.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        let n_obs = self.n_obs_steps as usize;
        let h = self.horizon as usize;
        let na = self.n_action_steps as usize;
        if n_obs == 0 || n_obs > MAX_OBS_STEPS {
            return Err(("n_obs_steps", "must be in 1..=8"));
        }
        if h == 0 || h > MAX_HORIZON {
            return Err(("horizon", "must be in 1..=1024"));
        }
        if na == 0 || na + n_obs > h + 1 {
            return Err(("n_action_steps", "must be in 1..=horizon-n_obs_steps+1"));
        }
        if self.state_dim == 0 || self.state_dim as usize > MAX_VEC_DIM {
            return Err(("state_dim", "must be in 1..=32"));
        }
        if self.action_dim == 0 || self.action_dim as usize > MAX_VEC_DIM {
            return Err(("action_dim", "must be in 1..=32"));
        }
        if self.n_cameras as usize > MAX_CAMERAS {
            return Err(("n_cameras", "must be in 0..=4"));
        }
        if self.env_state_dim as usize > MAX_VEC_DIM {
            return Err(("env_state_dim", "must be in 0..=32"));
        }
        if self.n_cameras == 0 && self.env_state_dim == 0 {
            return Err((
                "n_cameras",
                "a model without a camera needs an environment state (env_state_dim > 0)",
            ));
        }
        if self.n_cameras == 0 && self.image != ImageConfig::NO_CAMERA {
            return Err(("image", "must be ImageConfig::NO_CAMERA without a camera"));
        }
        if self.encoder.winograd_layers >> LAYER_CHANNELS.len() != 0 {
            return Err(("winograd_layers", "names a trunk layer beyond layer 4"));
        }
        let img = &self.image;
        if img.height == 0
            || img.width == 0
            || img.height as usize > MAX_IMAGE_SIDE
            || img.width as usize > MAX_IMAGE_SIDE
        {
            return Err(("image", "sides must be in 1..=1024"));
        }
        if let Some((rh, rw)) = img.resize {
            let fits = |r: u16, side: u16| {
                r > 0
                    && r as usize <= MAX_IMAGE_SIDE
                    && (side as usize) <= MAX_RESIZE_FACTOR * r as usize
            };
            if !fits(rh, img.height) || !fits(rw, img.width) {
                return Err((
                    "resize_shape",
                    "sides must be in 1..=1024 and at least 1/16 of the frame's",
                ));
            }
        }
        if let Some((ch, cw)) = img.crop {
            let (rh, rw) = img.resized_hw();
            if ch == 0 || cw == 0 || ch as usize > rh || cw as usize > rw {
                return Err((
                    "crop_shape",
                    "must be positive and fit within the (resized) image",
                ));
            }
        }
        let (eh, ew) = img.encoder_hw();
        if eh < 4 || ew < 4 {
            return Err(("image", "encoder input must be at least 4x4"));
        }
        let k = self.encoder.num_keypoints as usize;
        if k == 0 || k > MAX_KEYPOINTS {
            return Err(("spatial_softmax_num_keypoints", "must be in 1..=512"));
        }
        let u = &self.unet;
        let levels = u.down_dims.len();
        if levels == 0 {
            return Err(("down_dims", "must not be empty"));
        }
        if !h.is_multiple_of(1usize << levels) {
            return Err(("horizon", "must be a multiple of 2^len(down_dims)"));
        }
        // (checked before the divisibility test below: found by fuzzing, a zero divisor)
        if u.n_groups == 0 {
            return Err(("n_groups", "must be positive"));
        }
        for &d in &u.down_dims {
            if d == 0 || d as usize > MAX_UNET_CHANNELS / 2 {
                return Err(("down_dims", "each must be in 1..=4096"));
            }
            if d % u.n_groups as u32 != 0 {
                return Err(("n_groups", "must divide every down_dims entry"));
            }
        }
        if !u.down_dims[0].is_multiple_of(8) {
            return Err((
                "down_dims",
                "down_dims[0] must be a multiple of 8 (final GroupNorm uses 8 groups)",
            ));
        }
        if u.kernel_size == 0 || u.kernel_size.is_multiple_of(2) || u.kernel_size > 15 {
            return Err(("kernel_size", "must be odd and at most 15"));
        }
        if u.step_embed_dim < 4 || !u.step_embed_dim.is_multiple_of(2) || u.step_embed_dim > 4096 {
            return Err(("diffusion_step_embed_dim", "must be even, in 4..=4096"));
        }
        if let Some(r) = self.clip_sample {
            if !(r.is_finite() && r > 0.0) {
                return Err(("clip_sample_range", "must be finite and positive"));
            }
        }
        Ok(())
    }
}
