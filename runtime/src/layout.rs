//! Sizes that the blob format, the memory plan and the kernels agree on: the weight panel
//! width, the shape of a 2-D convolution, and the scratch each convolution needs. The memory
//! plan ([`crate::arena`]) sizes its op-local tensors from these rules and the kernels
//! ([`crate::kernels`]) rely on them; both read them here, so neither imports the other.
#![forbid(unsafe_code)]

/// Output channels per weight panel (the kernels' vector lanes): the converter packs every conv
/// and linear weight in panels of this many output channels.
pub const LANES: usize = 16;

/// Shape of a conv2d call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dShape {
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Square kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub pad: usize,
}

impl Conv2dShape {
    /// Output (height, width).
    pub const fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }
    /// Output elements.
    pub const fn out_len(&self) -> usize {
        let (a, b) = self.out_hw();
        self.cout * a * b
    }
}

/// Zero elements after the padded planes (the longest run's overshoot past the last plane:
/// ≤ 11·2 + 7 for a stride-2 run of 12 with a 7-wide kernel).
pub const TAIL: usize = 40;
/// Most kernel taps (kh·kw) a padded conv may have (the 7×7 stem).
pub const MAX_TAPS: usize = 49;

/// Elements of the padded buffer for an input of (cin, h, w) and padding `pad` on all sides.
pub const fn padded_len(cin: usize, h: usize, w: usize, pad: usize) -> usize {
    cin * (h + 2 * pad) * (w + 2 * pad) + TAIL
}

/// Elements of the scratch `kernels::conv2d_padded` needs for `s`.
pub const fn conv2d_scratch_len(s: &Conv2dShape) -> usize {
    if gathers(s) {
        let (ho, wo) = s.out_hw();
        s.cin * ho * wo + TAIL
    } else {
        padded_len(s.cin, s.h, s.w, s.pad)
    }
}

/// A 1×1 stride-2 conv without padding: gathered, then run as stride 1.
pub const fn gathers(s: &Conv2dShape) -> bool {
    s.k == 1 && s.stride == 2 && s.pad == 0
}

/// Whether `kernels::conv2d_padded` handles `s` (stride 1 or 2, at most [`MAX_TAPS`] taps, a
/// non-empty output).
pub const fn handles(s: &Conv2dShape) -> bool {
    (s.stride == 1 || s.stride == 2)
        && s.k >= 1
        && s.k * s.k <= MAX_TAPS
        && s.cin > 0
        && s.h + 2 * s.pad >= s.k
        && s.w + 2 * s.pad >= s.k
}

/// Points of the Winograd F(4×4, 3×3) transform domain (6×6).
pub const WINOGRAD_POINTS: usize = 36;

/// 4×4 Winograd output tiles along a side of `n` outputs.
pub const fn winograd_tiles(n: usize) -> usize {
    n.div_ceil(4)
}

/// Elements of the scratch `kernels::conv3x3_winograd` needs to run a (cin, h, w) → (cout, h, w)
/// conv `rows` rows of 4×4 tiles at a time: their transformed input V (36·cin·tiles, then a
/// zero tail) and products M (36·tiles·cout). One row (`rows` = 1) is the least it runs with;
/// [`winograd_rows_in`] is how many a scratch holds.
pub const fn winograd_scratch_len(cin: usize, cout: usize, rows: usize, w: usize) -> usize {
    let nt = rows * winograd_tiles(w);
    WINOGRAD_POINTS * cin * nt + TAIL + WINOGRAD_POINTS * nt * cout
}

/// The rows of tiles (at most the map's, ⌈h/4⌉) a scratch of `len` elements holds for
/// [`winograd_scratch_len`]; 0 if not even one.
pub const fn winograd_rows_in(cin: usize, cout: usize, h: usize, w: usize, len: usize) -> usize {
    let mut r = winograd_tiles(h);
    while r > 0 && winograd_scratch_len(cin, cout, r, w) > len {
        r -= 1;
    }
    r
}

/// Elements of the scratch `kernels::conv1d` (padding `pad`) or `kernels::conv_transpose1d_k4s2p1`
/// (`pad` 1) needs for a (cin, t) input: the zero-padded copy of the input and a zero tail.
pub const fn conv1d_scratch(cin: usize, t: usize, pad: usize) -> usize {
    cin * (t + 2 * pad) + TAIL
}
