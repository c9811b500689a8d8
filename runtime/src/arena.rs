//! The memory plan: where every buffer lives in the caller's arena. A pure function of the
//! model config; the converter runs the same function and stores the total in the header.
//!
//! ```text
//! [ frames: n_obs × n_cameras × H×W×3 u8 ][pad to 16]
//! [ f32 region:
//!     states    n_obs × (state_dim + env_state_dim)  normalised state queue (each slot: state,
//!               then environment state)
//!     features  n_obs × n_cameras·2K  encoder output cache, one per queue slot (cameras in order)
//!     cond      global_cond_dim        global conditioning of the last chunk
//!     chunk     horizon × action_dim   normalised sample being denoised / last chunk
//!     model_out horizon × action_dim   UNet output of the current step
//!     noise     horizon × action_dim   the last chunk's initial noise
//!     actions   n_action_steps × A     normalised action queue
//!     work      liveness-planned activations of one encoder run / one UNet call ]
//! ```
//!
//! The persistent regions live for the whole program. The work region is laid out by the
//! liveness-based [`crate::planner`] (the generic placer): [`model_graph`] describes the execution order of
//! one encoder run followed by one UNet call as ops and the tensors each uses (activations and
//! op-local scratch), and [`planner::greedy`] gives every tensor an offset. The encoder and UNet
//! never run at the same time, so their tensors share the region. [`encoder`](crate::encoder)
//! and [`unet`](crate::unet) take their buffers from [`Plan::bufs`] with the ids of
//! [`EncoderIds`] / [`UnetIds`], so the code that runs and the plan cannot drift apart without
//! the plan's overlap check or a length assertion failing.
//!
//! The lower bound [`Plan::lower_bound_bytes`] is the frames and persistent regions plus the
//! largest sum of (unpadded) tensor sizes alive at one op; the plan can only exceed it (padding,
//! fragmentation).
#![forbid(unsafe_code)]

use crate::config::{
    trunk_sides, Backbone, ModelConfig, LAYER_CHANNELS, MAX_BLOCKS, MAX_LEVELS, STEM_PAD,
};
use crate::layout::{
    conv1d_scratch, conv2d_scratch_len, padded_len, winograd_rows_in, winograd_scratch_len,
    Conv2dShape,
};
use crate::planner::{
    self, disjoint_mut, Graph, Kind, OpLabel, Phase, Stage, Tid, MAX_TENSORS, NONE,
};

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
    const EMPTY: EncBlockIds = EncBlockIds {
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
    const EMPTY: ResIds = ResIds {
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

/// The model's execution order (one encoder run, then one UNet call) and its tensor ids.
#[derive(Clone, Debug)]
pub struct ModelGraph {
    /// Ops and tensors.
    pub graph: Graph,
    /// The encoder's tensors.
    pub encoder: EncoderIds,
    /// The UNet's tensors.
    pub unet: UnetIds,
}

const X: u8 = u8::MAX;

fn enc_op(g: &mut Graph, stage: Stage, a: u8, b: u8, kind: Kind) {
    g.op(OpLabel {
        phase: Phase::Encoder,
        stage,
        a,
        b,
        kind,
    });
}

fn unet_op(g: &mut Graph, stage: Stage, a: u8, b: u8, kind: Kind) {
    g.op(OpLabel {
        phase: Phase::Unet,
        stage,
        a,
        b,
        kind,
    });
}

/// Most Winograd convs of a trunk (two per block at most).
const MAX_WINO: usize = 2 * MAX_BLOCKS;

/// Tile rows per block of each Winograd conv (index [`wino_index`]), and for each the op that
/// runs it, its scratch tensor and its geometry, filled in by [`encoder_graph`].
#[derive(Clone, Copy)]
struct WinoConvs {
    rows: [usize; MAX_WINO],
    /// (op, scratch tensor, cin, cout, h, w) of each Winograd conv, `None` for the others.
    at: [Option<(usize, Tid, [usize; 4])>; MAX_WINO],
}

/// Index of conv `conv` (1 or 2) of trunk block `block` (counted over all layers) in
/// [`WinoConvs`].
const fn wino_index(block: usize, conv: usize) -> usize {
    block * 2 + (conv - 1)
}

fn encoder_graph(g: &mut Graph, cfg: &ModelConfig, wc: &mut WinoConvs) -> EncoderIds {
    let (eh, ew) = cfg.image.encoder_hw();
    let (sh, sw) = (trunk_sides(eh), trunk_sides(ew));
    let bb = cfg.encoder.backbone;
    enc_op(g, Stage::Input, X, X, Kind::NormaliseCrop);
    // with a resize: the width pass's output over the crop's columns, all frame rows
    let resized = match cfg.image.resize {
        Some(_) => g.def(3 * cfg.image.height as usize * ew),
        None => NONE,
    };
    // written with the stem's zero border (the stem conv reads it in place)
    let img = g.def(padded_len(3, eh, ew, STEM_PAD));
    enc_op(g, Stage::Stem, X, X, Kind::ConvNormRelu);
    g.use_(img);
    let stem = g.def(64 * sh[0] * sw[0]);
    enc_op(g, Stage::Stem, X, X, Kind::Maxpool);
    g.use_(stem);
    let pool = g.def(64 * sh[1] * sw[1]);
    let mut x = pool;
    let mut blocks = [EncBlockIds::EMPTY; MAX_BLOCKS];
    let mut cin = 64;
    let mut flat = 0;
    for (layer, &width) in LAYER_CHANNELS.iter().enumerate() {
        let cout = bb.layer_out(layer);
        let (ho, wo) = (sh[layer + 2], sw[layer + 2]);
        let n = cout * ho * wo;
        for b in 0..bb.layers()[layer] {
            let (la, lb) = (layer as u8 + 1, b as u8);
            // block input sides (the previous layer's, or the pool's)
            let (hi, wi) = if b == 0 {
                (sh[layer + 1], sw[layer + 1])
            } else {
                (ho, wo)
            };
            let bin = if b == 0 { cin } else { cout };
            let shape = |cin: usize,
                         cout: usize,
                         h: usize,
                         w: usize,
                         k: usize,
                         stride: usize,
                         pad: usize| Conv2dShape {
                cin,
                h,
                w,
                cout,
                k,
                stride,
                pad,
            };
            let stride = Backbone::stride(layer, b);
            let enc = &cfg.encoder;
            let mut wino = |g: &mut Graph, conv: usize, [ci, co, h, w]: [usize; 4]| {
                let k = wino_index(flat, conv);
                let t = g.def(winograd_scratch_len(ci, co, wc.rows[k], w));
                wc.at[k] = Some((g.ops().len() - 1, t, [ci, co, h, w]));
                t
            };
            let mut ids = EncBlockIds::EMPTY;
            enc_op(g, Stage::Layer, la, lb, Kind::Conv1NormRelu);
            g.use_(x);
            if bb.bottleneck() {
                // conv1 1×1 (bin → width): a plain GEMM, no scratch
                ids.h = g.def(width * hi * wi);
                enc_op(g, Stage::Layer, la, lb, Kind::Conv2NormRelu);
                g.use_(ids.h);
                ids.ph = if enc.winograd(layer, b, 2) {
                    wino(g, 2, [width, width, hi, wi])
                } else {
                    g.def(conv2d_scratch_len(&shape(
                        width, width, hi, wi, 3, stride, 1,
                    )))
                };
                ids.h2 = g.def(width * ho * wo);
                // conv3 1×1 (width → 4·width): no scratch
                enc_op(g, Stage::Layer, la, lb, Kind::Conv3Norm);
                g.use_(ids.h2);
                ids.o = g.def(n);
            } else {
                ids.px = if enc.winograd(layer, b, 1) {
                    wino(g, 1, [bin, cout, hi, wi])
                } else {
                    g.def(conv2d_scratch_len(&shape(bin, cout, hi, wi, 3, stride, 1)))
                };
                ids.h = g.def(n);
                enc_op(g, Stage::Layer, la, lb, Kind::Conv2Norm);
                g.use_(ids.h);
                ids.ph = if enc.winograd(layer, b, 2) {
                    wino(g, 2, [cout, cout, ho, wo])
                } else {
                    g.def(conv2d_scratch_len(&shape(cout, cout, ho, wo, 3, 1, 1)))
                };
                ids.o = g.def(n);
            }
            if bb.has_downsample(layer, b) {
                enc_op(g, Stage::Layer, la, lb, Kind::DownsampleAddRelu);
                g.use_(x);
                g.use_(ids.o);
                ids.d = g.def(n);
                // stride 1 (a Bottleneck's layer 1): a plain GEMM, no scratch
                if stride == 2 {
                    ids.pd = g.def(conv2d_scratch_len(&shape(bin, cout, hi, wi, 1, 2, 0)));
                }
            } else {
                enc_op(g, Stage::Layer, la, lb, Kind::AddRelu);
                g.use_(x);
                g.use_(ids.o);
            }
            blocks[flat] = ids;
            flat += 1;
            x = ids.o;
        }
        cin = cout;
    }
    let k = cfg.encoder.num_keypoints as usize;
    enc_op(g, Stage::Softmax, X, X, Kind::KeypointConv);
    g.use_(x);
    let logits = g.def(k * sh[5] * sw[5]);
    enc_op(g, Stage::Softmax, X, X, Kind::SpatialSoftmax);
    g.use_(logits);
    let kps = g.def(2 * k);
    enc_op(g, Stage::Head, X, X, Kind::LinearRelu);
    g.use_(kps);
    EncoderIds {
        resized,
        img,
        stem,
        pool,
        blocks,
        logits,
        kps,
    }
}

/// Geometry of one residual block, for the graph.
struct Rb {
    stage: Stage,
    a: u8,
    b: u8,
    cin: usize,
    cout: usize,
    t: usize,
    /// Elements of the output buffer (cout·t, or the concatenation buffer).
    y_size: usize,
}

fn res_block(g: &mut Graph, cfg: &ModelConfig, mcond: Tid, x: Tid, r: Rb) -> ResIds {
    let film_n = if cfg.unet.film_scale {
        2 * r.cout
    } else {
        r.cout
    };
    let mut ids = ResIds::EMPTY;
    let k = cfg.unet.kernel_size as usize;
    let pad = k / 2;
    unet_op(g, r.stage, r.a, r.b, Kind::Conv1GnMish);
    g.set_macs((r.cout * r.cin * k * r.t) as u64);
    g.use_(x);
    ids.p1 = g.def(conv1d_scratch(r.cin, r.t, pad));
    ids.h = g.def(r.cout * r.t);
    unet_op(g, r.stage, r.a, r.b, Kind::Film);
    g.set_macs((cfg.cond_dim() * film_n) as u64);
    g.use_(mcond);
    g.use_(ids.h);
    ids.film = g.def(film_n);
    unet_op(g, r.stage, r.a, r.b, Kind::Conv2GnMish);
    g.set_macs((r.cout * r.cout * k * r.t) as u64);
    g.use_(ids.h);
    ids.p2 = g.def(conv1d_scratch(r.cout, r.t, pad));
    ids.y = g.def(r.y_size);
    if r.cin != r.cout {
        unet_op(g, r.stage, r.a, r.b, Kind::ResidualConvAdd);
        g.set_macs((r.cout * r.cin * r.t) as u64);
        g.use_(x);
        g.use_(ids.y);
        ids.pr = g.def(conv1d_scratch(r.cin, r.t, 0));
        ids.r = g.def(r.cout * r.t);
    } else {
        unet_op(g, r.stage, r.a, r.b, Kind::Add);
        g.use_(x);
        g.use_(ids.y);
    }
    ids
}

fn unet_graph(g: &mut Graph, cfg: &ModelConfig) -> UnetIds {
    let u = &cfg.unet;
    let levels = u.down_dims.len();
    let dims = |l: usize| u.down_dims[l] as usize;
    let a = cfg.action_dim as usize;
    let mut t = cfg.horizon as usize;
    unet_op(g, Stage::Cond, X, X, Kind::Mish);
    let mcond = g.def(cfg.cond_dim());
    unet_op(g, Stage::Input, X, X, Kind::Transpose);
    let xin = g.def(a * t);
    let mut ids = UnetIds {
        mcond,
        xin,
        blocks: [ResIds::EMPTY; MAX_RES_BLOCKS],
        down: [NONE; MAX_LEVELS],
        skip: [NONE; MAX_LEVELS],
        up: [NONE; MAX_LEVELS],
        fin_f: NONE,
        fin_o: NONE,
        pdown: [NONE; MAX_LEVELS],
        pup: [NONE; MAX_LEVELS],
        pfin_f: NONE,
        pfin_o: NONE,
    };
    let mut skip_of_level = [NONE; MAX_LEVELS];
    let mut x = xin;
    let mut blocks = [ResIds::EMPTY; MAX_RES_BLOCKS];
    let mut bi = 0;
    let mut block = |g: &mut Graph, x: Tid, r: Rb| {
        let b = res_block(g, cfg, mcond, x, r);
        blocks[bi] = b;
        bi += 1;
        b.y
    };
    for (l, skip) in skip_of_level.iter_mut().enumerate().take(levels) {
        let cin = if l == 0 { a } else { dims(l - 1) };
        let c = dims(l);
        let la = l as u8;
        let rb = |b: u8, cin: usize| Rb {
            stage: Stage::Down,
            a: la,
            b,
            cin,
            cout: c,
            t,
            y_size: c * t,
        };
        x = block(g, x, rb(0, cin));
        x = block(g, x, rb(1, c));
        *skip = x;
        if l + 1 < levels {
            let to = t / 2;
            unet_op(g, Stage::Down, la, X, Kind::DownsampleConv);
            g.set_macs((c * c * 3 * to) as u64);
            g.use_(x);
            ids.pdown[l] = g.def(conv1d_scratch(c, t, 1));
            let out = g.def(c * to);
            ids.down[l] = out;
            x = out;
            t = to;
        }
    }
    let dl = dims(levels - 1);
    let mid = |b: u8, y_size: usize| Rb {
        stage: Stage::Mid,
        a: X,
        b,
        cin: dl,
        cout: dl,
        t,
        y_size,
    };
    x = block(g, x, mid(0, dl * t));
    // the last mid block writes the first half of up level 0's concatenation buffer
    let y1 = if levels > 1 { 2 * dl * t } else { dl * t };
    x = block(g, x, mid(1, y1));
    for i in 0..levels - 1 {
        let (dout, din) = (dims(levels - 2 - i), dims(levels - 1 - i));
        let skip = skip_of_level[levels - 1 - i];
        ids.skip[i] = skip;
        let ia = i as u8;
        unet_op(g, Stage::Up, ia, X, Kind::ConcatSkip);
        g.use_(x);
        g.use_(skip);
        let rb = |b: u8, cin: usize| Rb {
            stage: Stage::Up,
            a: ia,
            b,
            cin,
            cout: dout,
            t,
            y_size: dout * t,
        };
        x = block(g, x, rb(0, 2 * din));
        x = block(g, x, rb(1, dout));
        unet_op(g, Stage::Up, ia, X, Kind::UpsampleConvT);
        g.set_macs((dout * dout * 4 * t) as u64);
        g.use_(x);
        ids.pup[i] = g.def(conv1d_scratch(dout, t, 1));
        let to = 2 * t;
        // the next up level concatenates its skip behind this output
        let size = if i + 2 < levels {
            2 * dout * to
        } else {
            dout * to
        };
        ids.up[i] = g.def(size);
        x = ids.up[i];
        t = to;
    }
    ids.blocks = blocks;
    let d0 = dims(0);
    unet_op(g, Stage::Final, X, X, Kind::ConvGnMish);
    g.set_macs((d0 * d0 * cfg.unet.kernel_size as usize * t) as u64);
    g.use_(x);
    ids.pfin_f = g.def(conv1d_scratch(d0, t, cfg.unet.kernel_size as usize / 2));
    ids.fin_f = g.def(d0 * t);
    unet_op(g, Stage::Final, X, X, Kind::Conv1x1);
    g.set_macs((a * d0 * t) as u64);
    g.use_(ids.fin_f);
    ids.pfin_o = g.def(conv1d_scratch(d0, t, 0));
    ids.fin_o = g.def(a * t);
    unet_op(g, Stage::Output, X, X, Kind::Transpose);
    g.use_(ids.fin_o);
    ids
}

/// Where a chunk in progress may pause, leaving the arena's work region to other work (an
/// encoder run for the frame of the next control tick, say) until it resumes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Pauses {
    /// Between DDIM steps only: nothing of a UNet call outlives it, so the encoder and the
    /// UNet share the work region freely. The plan the blob header records.
    #[default]
    Steps,
    /// Also between any two UNet ops: the UNet tensors alive across an op boundary (the
    /// skips, the current activation, Mish(cond)) must not share memory with the encoder's.
    Ops,
}

/// The execution order of one encoder run followed by one UNet call, for `cfg` (which must have
/// passed [`ModelConfig::validate`]), pausable between steps.
pub fn model_graph(cfg: &ModelConfig) -> ModelGraph {
    model_graph_for(cfg, Pauses::Steps)
}

/// [`model_graph`] for the given pause points (the graph is [pausable](Graph::set_pausable)
/// for [`Pauses::Ops`]).
///
/// A Winograd conv ([`crate::kernels::conv3x3_winograd`]) gets a scratch of at least one row of
/// tiles; where the work region has room beside the tensors alive at that op (it is sized by the
/// worst op elsewhere, the stem on an 84×84 crop), its scratch grows to more rows, up to the
/// whole map, which the kernel then runs as one block (each weight read once per conv instead
/// of once per row of tiles). The work region never grows for it: the plan with one row per
/// conv is kept unless the grown one fits in the same extent.
pub fn model_graph_for(cfg: &ModelConfig, pauses: Pauses) -> ModelGraph {
    let build = |wc: &mut WinoConvs| {
        let mut graph = Graph::new();
        graph.set_pausable(pauses == Pauses::Ops);
        // no camera: no encoder run, the graph is one UNet call
        let encoder = if cfg.has_cameras() {
            encoder_graph(&mut graph, cfg, wc)
        } else {
            EncoderIds::NONE
        };
        let unet = unet_graph(&mut graph, cfg);
        ModelGraph {
            graph,
            encoder,
            unet,
        }
    };
    let mut wc = WinoConvs {
        rows: [1; MAX_WINO],
        at: [None; MAX_WINO],
    };
    let first = build(&mut wc);
    if wc.at.iter().all(Option::is_none) {
        return first;
    }
    let extent = planner::greedy(&first.graph).extent;
    let g = &first.graph;
    let (bound, _) = g.lower_bound();
    // what a pause between UNet ops may keep beside an encoder op (pausable graphs)
    let kept = if g.pausable() {
        (0..g.ops().len())
            .filter(|&i| g.ops()[i].phase == Phase::Unet)
            .map(|i| g.kept_after(i))
            .max()
            .unwrap_or(0)
    } else {
        0
    };
    let mut room = [1usize; MAX_WINO];
    for (k, at) in wc.at.iter().enumerate() {
        if let Some((op, t, [ci, co, h, w])) = *at {
            let own = g.tensors()[t as usize].size;
            let free = bound.saturating_sub(g.live_at(op) + kept) + own;
            room[k] = winograd_rows_in(ci, co, h, w, free).max(1);
        }
    }
    // The placer is greedy: grown scratches can fragment the region even where the bound has
    // room. Grow one conv at a time, the deepest layers first (their weights are the largest,
    // and a whole-map block reads them once instead of once per row of tiles), keeping each
    // growth only where the extent stays.
    let mut best = first;
    for k in (0..MAX_WINO).rev() {
        let mut r = room[k];
        while r > wc.rows[k] {
            let mut trial = wc;
            trial.rows[k] = r;
            let m = build(&mut trial);
            if planner::greedy(&m.graph).extent <= extent {
                wc.rows[k] = r;
                best = m;
                break;
            }
            r -= 1;
        }
    }
    best
}

/// Offsets (in f32 elements from the start of the f32 region) and sizes of everything.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    /// Bytes of the u8 frame queue, n_obs × n_cameras frames (before the f32 region, padded to
    /// 16).
    pub frame_bytes: usize,
    /// Bytes of one camera's frame (0 without a camera).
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
    /// Start of the planned work region.
    pub work: usize,
    /// Elements of the work region.
    pub work_len: usize,
    /// f32 elements in all.
    pub f32_len: usize,
    /// The encoder's tensor ids.
    pub encoder: EncoderIds,
    /// The UNet's tensor ids.
    pub unet: UnetIds,
    /// (offset within the work region, elements) of every tensor of [`model_graph`].
    pub spans: [(usize, usize); MAX_TENSORS],
    /// Arena bytes needed.
    pub total_bytes: usize,
    /// Bytes that must be alive at once at the worst op (see the module docs).
    pub lower_bound_bytes: usize,
    /// The op of [`model_graph`] where the lower bound is reached.
    pub lower_bound_op: usize,
    /// The op where the planned work region reaches its end.
    pub peak_op: usize,
    /// Where a chunk in progress may pause.
    pub pauses: Pauses,
    /// Index in [`model_graph`] of the UNet's first op (the ones before are the encoder's).
    pub unet_op0: usize,
    /// Ops of one UNet call.
    pub unet_ops: usize,
    /// Multiply-accumulates of each UNet op, in execution order (`unet_ops` entries).
    pub unet_op_macs: [u64; planner::MAX_OPS],
}

impl Plan {
    /// (offset within the work region, elements) of tensor `t`; (0, 0) for [`NONE`].
    pub fn span(&self, t: Tid) -> (usize, usize) {
        if t == NONE {
            (0, 0)
        } else {
            self.spans[t as usize]
        }
    }
    /// The work-region offsets as a [`planner::Placement`] of [`model_graph`] (for checks such
    /// as [`planner::conflict`]).
    pub fn placement(&self) -> planner::Placement {
        let mut offsets = [0usize; MAX_TENSORS];
        for (o, s) in offsets.iter_mut().zip(&self.spans) {
            *o = s.0;
        }
        planner::Placement {
            offsets,
            extent: self.work_len,
        }
    }
    /// Disjoint mutable views of tensors `ids` (all alive at one op) in the work region `work`;
    /// [`NONE`] gives an empty slice.
    pub fn bufs<'w, const N: usize>(
        &self,
        work: &'w mut [f32],
        ids: [Tid; N],
    ) -> [&'w mut [f32]; N] {
        disjoint_mut(work, ids.map(|t| self.span(t)))
    }
}

fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

/// The whole plan for `cfg` (which must have passed [`ModelConfig::validate`]), pausable
/// between DDIM steps: the plan the blob header records.
pub fn plan(cfg: &ModelConfig) -> Plan {
    plan_for(cfg, Pauses::Steps)
}

/// The whole plan for `cfg` with the given pause points.
pub fn plan_for(cfg: &ModelConfig, pauses: Pauses) -> Plan {
    let n_obs = cfg.n_obs_steps as usize;
    let n_cams = cfg.n_cameras as usize;
    let frame_len = if n_cams == 0 {
        0
    } else {
        cfg.image.frame_bytes()
    };
    let frame_bytes = round_up(n_obs * n_cams * frame_len, 16);
    let chunk_len = cfg.chunk_len();
    let mut off = 0usize;
    let mut persistent = 0usize;
    let mut take = |n: usize| {
        let o = off;
        off += round_up(n, 4);
        persistent += n;
        o
    };
    let states = take(n_obs * cfg.low_dim());
    let features = take(n_obs * cfg.image_feature_dim());
    let cond = take(cfg.global_cond_dim());
    let chunk = take(chunk_len);
    let model_out = take(chunk_len);
    let noise = take(chunk_len);
    let actions = take(cfg.n_action_steps as usize * cfg.action_dim as usize);
    let mg = model_graph_for(cfg, pauses);
    let placed = planner::greedy(&mg.graph);
    let ops = mg.graph.ops();
    let unet_op0 = ops
        .iter()
        .position(|o| o.phase == Phase::Unet)
        .unwrap_or(ops.len());
    let unet_ops = ops.len() - unet_op0;
    let mut unet_op_macs = [0u64; planner::MAX_OPS];
    unet_op_macs[..unet_ops].copy_from_slice(&mg.graph.macs()[unet_op0..]);
    let work = take(placed.extent);
    let f32_len = off;
    let mut spans = [(0usize, 0usize); MAX_TENSORS];
    for (i, t) in mg.graph.tensors().iter().enumerate() {
        spans[i] = (placed.offsets[i], t.size);
    }
    let (lb, lower_bound_op) = mg.graph.lower_bound();
    // `persistent` now also counts the work region; the bound counts exact sizes instead
    let persistent = persistent - placed.extent;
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
        work_len: placed.extent,
        f32_len,
        encoder: mg.encoder,
        unet: mg.unet,
        spans,
        total_bytes: frame_bytes + 4 * f32_len,
        lower_bound_bytes: n_obs * n_cams * frame_len + 4 * (persistent + lb),
        lower_bound_op,
        peak_op: planner::peak_op(&mg.graph, &placed),
        pauses,
        unet_op0,
        unet_ops,
        unet_op_macs,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::*;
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
                for (horizon, a, film_scale) in
                    [(16u16, 2u16, true), (32, 16, false), (64, 7, true)]
                {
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
}
