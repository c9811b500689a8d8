//! A liveness-based memory planner, as TFLM's `GreedyMemoryPlanner` and ExecuTorch's greedy
//! planner lay out arenas: the model is described as an execution order of ops, each tensor
//! (an activation buffer or an op-local scratch) has a size and the first and last op that use
//! it; tensors are placed largest first, each at the lowest offset where it does not overlap
//! an already placed tensor whose lifetime overlaps its own.
//!
//! Everything here is fixed-capacity (no alloc) and deterministic: the plan is a pure function
//! of the graph, and the graph a pure function of the model config (`crate::arena`).
#![forbid(unsafe_code)]

use core::fmt;

/// Most tensors one graph may hold (the model graph has at most 324: a ResNet152 trunk and 4
/// UNet levels; 155 with ResNet18).
pub const MAX_TENSORS: usize = 344;
/// Most ops one graph may hold (the model graph has at most 284: a ResNet152 trunk and 4 UNet
/// levels; 108 with ResNet18).
pub const MAX_OPS: usize = 304;
/// Every tensor starts at a multiple of this many f32 elements (16 bytes).
pub const ALIGN_ELEMS: usize = 4;

/// A tensor's index in its graph.
pub type Tid = u16;
/// "No tensor" (an optional buffer that the config does not need).
pub const NONE: Tid = Tid::MAX;

/// Which part of the model an op belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Phase {
    /// The vision encoder (one image).
    Encoder,
    /// One UNet call (one denoising step).
    Unet,
}

/// Where in the model an op is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Stage {
    /// `input`.
    Input,
    /// `stem`.
    Stem,
    /// `layer`.
    Layer,
    /// `softmax`.
    Softmax,
    /// `head`.
    Head,
    /// `cond`.
    Cond,
    /// `down`.
    Down,
    /// `mid`.
    Mid,
    /// `up`.
    Up,
    /// `final`.
    Final,
    /// `output`.
    Output,
}

impl Stage {
    /// The name reports print.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Input => "input",
            Stage::Stem => "stem",
            Stage::Layer => "layer",
            Stage::Softmax => "softmax",
            Stage::Head => "head",
            Stage::Cond => "cond",
            Stage::Down => "down",
            Stage::Mid => "mid",
            Stage::Up => "up",
            Stage::Final => "final",
            Stage::Output => "output",
        }
    }
}

/// What an op does (fused in-place steps joined by `+`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// `normalise+crop`.
    NormaliseCrop,
    /// `conv+norm+relu`.
    ConvNormRelu,
    /// `maxpool`.
    Maxpool,
    /// `conv1+norm+relu`.
    Conv1NormRelu,
    /// `conv2+norm`.
    Conv2Norm,
    /// `conv2+norm+relu` (a Bottleneck's 3×3).
    Conv2NormRelu,
    /// `conv3+norm` (a Bottleneck's expanding 1×1).
    Conv3Norm,
    /// `downsample+add+relu`.
    DownsampleAddRelu,
    /// `add+relu`.
    AddRelu,
    /// `keypoint conv`.
    KeypointConv,
    /// `spatial softmax`.
    SpatialSoftmax,
    /// `linear+relu`.
    LinearRelu,
    /// `mish`.
    Mish,
    /// `transpose`.
    Transpose,
    /// `conv1+gn+mish`.
    Conv1GnMish,
    /// `film`.
    Film,
    /// `conv2+gn+mish`.
    Conv2GnMish,
    /// `residual conv+add`.
    ResidualConvAdd,
    /// `add`.
    Add,
    /// `downsample conv`.
    DownsampleConv,
    /// `concat skip`.
    ConcatSkip,
    /// `upsample convT`.
    UpsampleConvT,
    /// `conv+gn+mish`.
    ConvGnMish,
    /// `1x1 conv`.
    Conv1x1,
}

impl Kind {
    /// The name reports print.
    pub const fn name(self) -> &'static str {
        match self {
            Kind::NormaliseCrop => "normalise+crop",
            Kind::ConvNormRelu => "conv+norm+relu",
            Kind::Maxpool => "maxpool",
            Kind::Conv1NormRelu => "conv1+norm+relu",
            Kind::Conv2Norm => "conv2+norm",
            Kind::Conv2NormRelu => "conv2+norm+relu",
            Kind::Conv3Norm => "conv3+norm",
            Kind::DownsampleAddRelu => "downsample+add+relu",
            Kind::AddRelu => "add+relu",
            Kind::KeypointConv => "keypoint conv",
            Kind::SpatialSoftmax => "spatial softmax",
            Kind::LinearRelu => "linear+relu",
            Kind::Mish => "mish",
            Kind::Transpose => "transpose",
            Kind::Conv1GnMish => "conv1+gn+mish",
            Kind::Film => "film",
            Kind::Conv2GnMish => "conv2+gn+mish",
            Kind::ResidualConvAdd => "residual conv+add",
            Kind::Add => "add",
            Kind::DownsampleConv => "downsample conv",
            Kind::ConcatSkip => "concat skip",
            Kind::UpsampleConvT => "upsample convT",
            Kind::ConvGnMish => "conv+gn+mish",
            Kind::Conv1x1 => "1x1 conv",
        }
    }
}

/// What an op is, for reports: `{phase} {stage}{a}{.b} {kind}`, e.g. `encoder layer2.0
/// downsample+add+relu` or `unet up.1.0 conv1+gn+mish`. Five bytes, so a graph stays small on
/// the stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpLabel {
    /// Encoder or UNet.
    pub phase: Phase,
    /// Stage.
    pub stage: Stage,
    /// First index (layer, level), or `u8::MAX`.
    pub a: u8,
    /// Second index (block), or `u8::MAX`.
    pub b: u8,
    /// The op itself.
    pub kind: Kind,
}

impl OpLabel {
    const EMPTY: OpLabel = OpLabel {
        phase: Phase::Encoder,
        stage: Stage::Input,
        a: u8::MAX,
        b: u8::MAX,
        kind: Kind::Add,
    };
}

impl fmt::Display for OpLabel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ph = match self.phase {
            Phase::Encoder => "encoder",
            Phase::Unet => "unet",
        };
        write!(f, "{ph} {}", self.stage.name())?;
        if self.a != u8::MAX {
            // the encoder's layers are numbered from 1 as torchvision names them
            if self.stage == Stage::Layer {
                write!(f, "{}", self.a)?;
            } else {
                write!(f, ".{}", self.a)?;
            }
        }
        if self.b != u8::MAX {
            write!(f, ".{}", self.b)?;
        }
        write!(f, " {}", self.kind.name())
    }
}

/// A tensor: size in f32 elements and the ops (inclusive) over which it is alive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TensorInfo {
    /// f32 elements.
    pub size: usize,
    /// Op that defines (writes) it.
    pub first: u16,
    /// Last op that reads or writes it.
    pub last: u16,
}

impl TensorInfo {
    /// Whether two lifetimes share an op.
    pub fn overlaps(&self, o: &TensorInfo) -> bool {
        self.first <= o.last && o.first <= self.last
    }
    /// Size rounded up to [`ALIGN_ELEMS`].
    pub fn padded(&self) -> usize {
        self.size.div_ceil(ALIGN_ELEMS) * ALIGN_ELEMS
    }
}

/// An execution order: ops and the tensors they use.
///
/// A graph may be *pausable*: then the UNet ops may be interrupted between any two of them
/// and a whole encoder run executed in the pause (a chunk computed a few ops per control
/// tick while every tick encodes its frame). Every UNet tensor alive across an op boundary
/// (written by one op, read by a later one) then conflicts with every encoder tensor, on top
/// of the usual lifetime overlaps ([`Graph::conflicts`]).
#[derive(Clone, Debug)]
pub struct Graph {
    tensors: [TensorInfo; MAX_TENSORS],
    n_tensors: usize,
    ops: [OpLabel; MAX_OPS],
    macs: [u64; MAX_OPS],
    n_ops: usize,
    pausable: bool,
}

impl Default for Graph {
    fn default() -> Self {
        Self::new()
    }
}

impl Graph {
    /// An empty graph.
    pub const fn new() -> Self {
        Graph {
            tensors: [TensorInfo {
                size: 0,
                first: 0,
                last: 0,
            }; MAX_TENSORS],
            n_tensors: 0,
            ops: [OpLabel::EMPTY; MAX_OPS],
            macs: [0; MAX_OPS],
            n_ops: 0,
            pausable: false,
        }
    }

    /// Makes the graph pausable between UNet ops (see the type's docs) or not.
    pub fn set_pausable(&mut self, on: bool) {
        self.pausable = on;
    }

    /// Whether the graph is pausable between UNet ops.
    pub fn pausable(&self) -> bool {
        self.pausable
    }

    /// Sets the multiply-accumulates of the current op.
    pub fn set_macs(&mut self, m: u64) {
        let c = self.cur() as usize;
        self.macs[c] = m;
    }

    /// Multiply-accumulates of each op (convolutions and linears; 0 for element-wise ops), in
    /// execution order.
    pub fn macs(&self) -> &[u64] {
        &self.macs[..self.n_ops]
    }

    /// The phase of the op that writes tensor `t`.
    pub fn phase_of(&self, t: usize) -> Phase {
        self.ops[self.tensors[t].first as usize].phase
    }

    /// Whether tensor `t` is a UNet tensor alive across an op boundary (one a pause between
    /// UNet ops must keep).
    pub fn crosses_pause(&self, t: usize) -> bool {
        let ti = &self.tensors[t];
        self.phase_of(t) == Phase::Unet && ti.first < ti.last
    }

    /// Whether tensors `a` and `b` must not share memory: their lifetimes overlap, or (in a
    /// pausable graph) one is an encoder tensor and the other a UNet tensor kept across a pause.
    pub fn conflicts(&self, a: usize, b: usize) -> bool {
        if self.tensors[a].overlaps(&self.tensors[b]) {
            return true;
        }
        if !self.pausable {
            return false;
        }
        let (pa, pb) = (self.phase_of(a), self.phase_of(b));
        (pa == Phase::Encoder && self.crosses_pause(b))
            || (pb == Phase::Encoder && self.crosses_pause(a))
    }

    /// Starts the next op; the `def`/`use_` calls that follow belong to it.
    pub fn op(&mut self, label: OpLabel) {
        // capacity: the model graph's op count is bounded (see MAX_OPS, tested at 4 levels)
        self.ops[self.n_ops] = label;
        self.n_ops += 1;
    }

    fn cur(&self) -> u16 {
        self.n_ops.saturating_sub(1) as u16
    }

    /// Defines a tensor of `size` elements, written by the current op.
    pub fn def(&mut self, size: usize) -> Tid {
        let c = self.cur();
        self.tensors[self.n_tensors] = TensorInfo {
            size,
            first: c,
            last: c,
        };
        self.n_tensors += 1;
        (self.n_tensors - 1) as Tid
    }

    /// Marks `t` as used by the current op (extends its lifetime).
    pub fn use_(&mut self, t: Tid) {
        if t != NONE {
            let c = self.cur();
            let ti = &mut self.tensors[t as usize];
            ti.last = ti.last.max(c);
        }
    }

    /// The tensors.
    pub fn tensors(&self) -> &[TensorInfo] {
        &self.tensors[..self.n_tensors]
    }

    /// The ops' labels, in execution order.
    pub fn ops(&self) -> &[OpLabel] {
        &self.ops[..self.n_ops]
    }

    /// Elements of the tensors alive at op `i` (exact sizes).
    pub fn live_at(&self, i: usize) -> usize {
        let i = i as u16;
        self.tensors()
            .iter()
            .filter(|t| t.first <= i && i <= t.last)
            .map(|t| t.size)
            .sum()
    }

    /// The lower bound: the largest number of elements alive at one op, and the first op where
    /// it is reached. In a pausable graph an encoder op may also run in any pause between UNet
    /// ops, with that pause's kept tensors alive beside its own: the bound is then the larger
    /// of the plain one and (encoder tensors at their worst op + kept tensors at the worst
    /// pause), reported at that encoder op.
    pub fn lower_bound(&self) -> (usize, usize) {
        let mut best = (0, 0);
        for i in 0..self.n_ops {
            let l = self.live_at(i);
            if l > best.0 {
                best = (l, i);
            }
        }
        if self.pausable {
            let (mut enc, mut enc_op) = (0, 0);
            let mut kept = 0;
            for i in 0..self.n_ops {
                match self.ops[i].phase {
                    Phase::Encoder => {
                        let l = self.live_at(i);
                        if l > enc {
                            (enc, enc_op) = (l, i);
                        }
                    }
                    Phase::Unet => kept = kept.max(self.kept_after(i)),
                }
            }
            if enc + kept > best.0 {
                best = (enc + kept, enc_op);
            }
        }
        best
    }

    /// Elements of the UNet tensors a pause right after op `i` keeps (written at or before
    /// `i`, read after it).
    pub fn kept_after(&self, i: usize) -> usize {
        let i = i as u16;
        (0..self.n_tensors)
            .filter(|&t| {
                let ti = &self.tensors[t];
                self.phase_of(t) == Phase::Unet && ti.first <= i && i < ti.last
            })
            .map(|t| self.tensors[t].size)
            .sum()
    }
}

/// Offsets (f32 elements) of a graph's tensors, and the extent they need.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    /// `offsets[t]` for every tensor of the graph (0 past its end).
    pub offsets: [usize; MAX_TENSORS],
    /// Elements the placement spans (the largest offset + padded size).
    pub extent: usize,
}

/// Greedy-by-size, first-fit placement: tensors sorted by size (largest first, ties by index),
/// each put at the lowest offset (multiple of [`ALIGN_ELEMS`]) where it overlaps no placed
/// tensor that it conflicts with ([`Graph::conflicts`]: alive at the same time, or kept across
/// a pause in which it runs).
pub fn greedy(g: &Graph) -> Placement {
    let ts = g.tensors();
    let n = ts.len();
    let mut order = [0 as Tid; MAX_TENSORS];
    for (i, o) in order[..n].iter_mut().enumerate() {
        *o = i as Tid;
    }
    order[..n].sort_unstable_by(|&a, &b| {
        ts[b as usize]
            .size
            .cmp(&ts[a as usize].size)
            .then(a.cmp(&b))
    });
    let mut offsets = [0usize; MAX_TENSORS];
    let mut placed = [0 as Tid; MAX_TENSORS];
    let mut n_placed = 0;
    let mut extent = 0;
    let mut live = [0 as Tid; MAX_TENSORS];
    for &t in &order[..n] {
        let ti = ts[t as usize];
        let sz = ti.padded();
        if sz == 0 {
            continue;
        }
        let mut m = 0;
        for &p in &placed[..n_placed] {
            if g.conflicts(p as usize, t as usize) {
                live[m] = p;
                m += 1;
            }
        }
        live[..m].sort_unstable_by_key(|&p| (offsets[p as usize], p));
        let mut off = 0;
        for &p in &live[..m] {
            let po = offsets[p as usize];
            if po >= off + sz {
                break;
            }
            off = off.max(po + ts[p as usize].padded());
        }
        offsets[t as usize] = off;
        extent = extent.max(off + sz);
        placed[n_placed] = t;
        n_placed += 1;
    }
    Placement { offsets, extent }
}

/// The first pair of conflicting tensors ([`Graph::conflicts`]) whose (exact) ranges overlap,
/// if any.
pub fn conflict(g: &Graph, p: &Placement) -> Option<(Tid, Tid)> {
    let ts = g.tensors();
    for (i, a) in ts.iter().enumerate() {
        for (j, b) in ts.iter().enumerate().skip(i + 1) {
            if a.size == 0 || b.size == 0 || !g.conflicts(i, j) {
                continue;
            }
            let (oa, ob) = (p.offsets[i], p.offsets[j]);
            if oa < ob + b.size && ob < oa + a.size {
                return Some((i as Tid, j as Tid));
            }
        }
    }
    None
}

/// The op where the placement reaches its extent (the first op whose live tensors end highest).
pub fn peak_op(g: &Graph, p: &Placement) -> usize {
    let mut best = (0, 0);
    for i in 0..g.ops().len() {
        let i16 = i as u16;
        let top = g
            .tensors()
            .iter()
            .enumerate()
            .filter(|(_, t)| t.first <= i16 && i16 <= t.last && t.size > 0)
            .map(|(k, t)| p.offsets[k] + t.padded())
            .max()
            .unwrap_or(0);
        if top > best.0 {
            best = (top, i);
        }
    }
    best.1
}

/// Splits `work` into `N` disjoint mutable slices, `spans[i] = (offset, len)` (elements). Zero
/// lengths give empty slices. Panics if two non-empty spans overlap or one runs past `work`
/// (a planner bug: the tensors of one op never overlap).
pub fn disjoint_mut<'w, const N: usize>(
    work: &'w mut [f32],
    spans: [(usize, usize); N],
) -> [&'w mut [f32]; N] {
    let mut order = [0usize; N];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    order.sort_unstable_by_key(|&i| spans[i].0);
    let mut out: [&'w mut [f32]; N] = core::array::from_fn(|_| <&mut [f32]>::default());
    let mut rest: &'w mut [f32] = work;
    let mut cur = 0usize;
    for &i in &order {
        let (off, len) = spans[i];
        if len == 0 {
            continue;
        }
        assert!(off >= cur, "planned buffers overlap");
        let r = core::mem::take(&mut rest);
        let (_, r) = r.split_at_mut(off - cur);
        let (a, r) = r.split_at_mut(len);
        out[i] = a;
        rest = r;
        cur = off + len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lbl() -> OpLabel {
        OpLabel {
            phase: Phase::Unet,
            stage: Stage::Mid,
            a: u8::MAX,
            b: u8::MAX,
            kind: Kind::Add,
        }
    }

    #[test]
    fn chain_reuses_memory() {
        // a → b → c → d, each only alive across its producer and consumer: two buffers suffice
        let mut g = Graph::new();
        g.op(lbl());
        let mut prev = g.def(100);
        for _ in 0..3 {
            g.op(lbl());
            g.use_(prev);
            prev = g.def(100);
        }
        let p = greedy(&g);
        assert_eq!(conflict(&g, &p), None);
        assert_eq!(p.extent, 200);
        assert_eq!(g.lower_bound().0, 200);
    }

    #[test]
    fn fills_gaps_first_fit() {
        let mut g = Graph::new();
        g.op(lbl());
        let big = g.def(1000);
        let small = g.def(8);
        g.op(lbl());
        g.use_(small);
        let mid = g.def(500); // big is dead: goes to offset 0
        g.op(lbl());
        g.use_(mid);
        g.use_(small);
        let p = greedy(&g);
        assert_eq!(conflict(&g, &p), None);
        assert_eq!(p.offsets[big as usize], 0);
        assert_eq!(p.offsets[mid as usize], 0);
        assert_eq!(p.offsets[small as usize], 1000);
        assert_eq!(p.extent, 1008);
        assert_eq!(peak_op(&g, &p), 0);
    }

    #[test]
    fn disjoint_slices() {
        let mut w = [0.0f32; 32];
        let [a, b, c] = disjoint_mut(&mut w, [(16, 4), (0, 8), (30, 0)]);
        assert_eq!((a.len(), b.len(), c.len()), (4, 8, 0));
        a.fill(1.0);
        b.fill(2.0);
        assert_eq!(w[16], 1.0);
        assert_eq!(w[7], 2.0);
        assert_eq!(w[8], 0.0);
    }

    #[test]
    #[should_panic(expected = "overlap")]
    fn disjoint_slices_refuse_overlap() {
        let mut w = [0.0f32; 32];
        let _ = disjoint_mut(&mut w, [(0, 8), (4, 8)]);
    }
}
