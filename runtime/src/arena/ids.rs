//! The tensor ids of the model graph, per encoder block and UNet residual block: how the
//! encoder and the UNet name the buffers they take from the plan ([`Plan::bufs`]).
//!
//! [`Plan::bufs`]: super::Plan::bufs
#![forbid(unsafe_code)]

use crate::config::{MAX_BLOCKS, MAX_LEVELS};
use crate::planner::{Tid, NONE};

/// One trunk block's tensors (a BasicBlock or a Bottleneck).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncBlockIds {
    /// conv1 → norm → ReLU output.
    pub h: Tid,
    /// A Bottleneck's conv2 → norm → ReLU output ([`NONE`] in a BasicBlock).
    pub h2: Tid,
    /// The last conv → norm output (conv2 of a BasicBlock, conv3 of a Bottleneck), then the
    /// block output (residual added, ReLU) in place.
    pub o: Tid,
    /// Downsample projection of the identity ([`NONE`] without one).
    pub d: Tid,
    /// conv1's zero-padded copy of the block input (op-local scratch of
    /// [`crate::kernels::padded`]); [`NONE`] for a Bottleneck's 1×1 conv1, which runs
    /// without one.
    pub px: Tid,
    /// conv2's zero-padded copy of `h` (op-local scratch).
    pub ph: Tid,
    /// The downsample's gathered copy of the block input (op-local; [`NONE`] without one or
    /// where it has stride 1).
    pub pd: Tid,
}

impl EncBlockIds {
    pub(super) const EMPTY: EncBlockIds = EncBlockIds {
        h: NONE,
        h2: NONE,
        o: NONE,
        d: NONE,
        px: NONE,
        ph: NONE,
        pd: NONE,
    };
}

/// The encoder's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderIds {
    /// With a resize: the normalised frame resized along its width, over the crop's columns
    /// (3 × frame height × crop width, CHW); [`NONE`] without one.
    pub resized: Tid,
    /// Normalised, (resized,) cropped CHW input.
    pub img: Tid,
    /// Stem conv → norm → ReLU output.
    pub stem: Tid,
    /// Max-pool output.
    pub pool: Tid,
    /// The trunk's blocks in execution order ([`crate::config::Backbone::blocks`] of them;
    /// the rest [`NONE`]).
    pub blocks: [EncBlockIds; MAX_BLOCKS],
    /// Keypoint conv logits (K, h, w), softmaxed in place.
    pub logits: Tid,
    /// The 2K expected keypoint coordinates.
    pub kps: Tid,
}

impl EncoderIds {
    /// The ids of a model without a camera: no encoder tensor.
    pub const NONE: EncoderIds = EncoderIds {
        resized: NONE,
        img: NONE,
        stem: NONE,
        pool: NONE,
        blocks: [EncBlockIds::EMPTY; MAX_BLOCKS],
        logits: NONE,
        kps: NONE,
    };
}

/// One UNet residual block's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResIds {
    /// conv1 → GN → Mish output, FiLM applied in place.
    pub h: Tid,
    /// FiLM linear output.
    pub film: Tid,
    /// conv2 → GN → Mish output, residual added in place: the block output. For the block that
    /// feeds an up level it is the whole concatenation buffer (the skip is copied behind it).
    pub y: Tid,
    /// Residual 1×1 conv output ([`NONE`] when cin == cout).
    pub r: Tid,
    /// conv1's zero-padded copy of the block input (op-local scratch of
    /// [`crate::kernels::padded`]).
    pub p1: Tid,
    /// conv2's zero-padded copy of `h` (op-local).
    pub p2: Tid,
    /// The residual conv's copy of the block input (op-local; [`NONE`] without one).
    pub pr: Tid,
}

impl ResIds {
    pub(super) const EMPTY: ResIds = ResIds {
        h: NONE,
        film: NONE,
        y: NONE,
        r: NONE,
        p1: NONE,
        p2: NONE,
        pr: NONE,
    };
}

/// Most residual blocks in the UNet (two per down level, two mid, two per up level).
pub const MAX_RES_BLOCKS: usize = 4 * MAX_LEVELS;

/// The UNet's tensors (one call).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnetIds {
    /// Mish([step embedding, global_cond]).
    pub mcond: Tid,
    /// The sample transposed to (A, T).
    pub xin: Tid,
    /// Residual blocks in execution order: down levels, mid, up levels.
    pub blocks: [ResIds; MAX_RES_BLOCKS],
    /// Output of each down level's stride-2 conv (all but the last level).
    pub down: [Tid; MAX_LEVELS],
    /// The skip each up level concatenates (a down level's output, kept alive until then).
    pub skip: [Tid; MAX_LEVELS],
    /// Each up level's transposed-conv output (the next up level's concatenation buffer).
    pub up: [Tid; MAX_LEVELS],
    /// Final Conv1dBlock output.
    pub fin_f: Tid,
    /// Final 1×1 conv output (A, T).
    pub fin_o: Tid,
    /// Op-local padded-input scratch of each down level's stride-2 conv.
    pub pdown: [Tid; MAX_LEVELS],
    /// Op-local padded-input scratch of each up level's transposed conv.
    pub pup: [Tid; MAX_LEVELS],
    /// Op-local scratch of the final Conv1dBlock.
    pub pfin_f: Tid,
    /// Op-local scratch of the final 1×1 conv.
    pub pfin_o: Tid,
}
