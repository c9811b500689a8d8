//! The model's execution order: one encoder run followed by one UNet call, as the ops of a
//! [`Graph`] and the tensors each op uses (activations and op-local scratch), with the points
//! where a chunk in progress may pause ([`Pauses`]) and the Winograd scratches grown into the
//! room the work region has.
#![forbid(unsafe_code)]

use super::ids::{EncBlockIds, EncoderIds, ResIds, UnetIds, MAX_RES_BLOCKS};
use crate::config::{
    trunk_sides, Backbone, ModelConfig, LAYER_CHANNELS, MAX_BLOCKS, MAX_LEVELS, STEM_PAD,
};
use crate::layout::{
    conv1d_scratch, conv2d_scratch_len, padded_len, winograd_rows_in, winograd_scratch_len,
    Conv2dShape,
};
use crate::planner::{self, Graph, Kind, OpLabel, Phase, Stage, Tid, NONE};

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
