//! The integer tiles' quantiser: the padded copy's activations rounded in place to 16-bit
//! integers, two input channels per 32-bit word, under one scale for the whole input; the
//! bound on the i32 sums that sets how often the tiles move them into f32; and where the tiles
//! read a channel pair's i8 weights.
#![forbid(unsafe_code)]

use crate::kernels::simd::LANES;
use crate::layout::MAX_TAPS;

/// The most pair products (`w₀·x₀ + w₁·x₁`, |w| ≤ 128, |x| ≤ 32767, so each at most
/// 2·128·32767 in magnitude) an i32 sum of the integer tiles can take without overflowing.
pub const MAX_PAIR_PRODUCTS: usize = i32::MAX as usize / (2 * 128 * 32767);

/// Channel pairs an integer tile accumulates in i32 before it moves the sums into f32: each pair
/// adds one pair product per tap (9 taps: 28 pairs; 5: 51; 1: 256).
pub const fn flush_pairs(taps: usize) -> usize {
    MAX_PAIR_PRODUCTS / taps
}

/// The activation scale of the integer tiles for an input whose largest |x| has the bits
/// `max_bits` (an f32 with the sign bit clear): max ↦ 32767; 1 for an all-zero input; NaN where
/// the input holds a NaN or an infinity, so that every output is NaN, as the f32 path's would
/// be (an f32 `max` would drop a NaN; the bits of a non-negative f32 order as integers, NaN and
/// infinity above every finite value).
pub fn act_scale(max_bits: u32) -> f32 {
    if max_bits >= f32::INFINITY.to_bits() {
        f32::NAN
    } else if max_bits == 0 {
        1.0
    } else {
        f32::from_bits(max_bits) / 32767.0
    }
}

/// 1.5·2²³: adding it to an f32 below 2²² in magnitude rounds that to an integer n (ties to
/// even, in the default rounding mode), and the sum's bits are then `MAGIC.to_bits() + n`: the
/// low 16 bits are n as an i16. No float-to-int conversion, so the quantiser vectorises.
const MAGIC: f32 = 12_582_912.0;

/// `v / scale` rounded to the nearest integer, ties to even (`inv` = 1 / scale; |v·inv| ≤
/// 32767.5 by the choice of scale). Unspecified where `inv` is NaN (the outputs are NaN then).
#[inline(always)]
pub fn quantise_one(v: f32, inv: f32) -> i32 {
    ((v * inv + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32)
}

/// Two quantised activations in one word: channel 2k in the low half, 2k + 1 in the high.
#[inline(always)]
fn pair_word(a: f32, b: f32, inv: f32) -> f32 {
    let lo = (a * inv + MAGIC).to_bits() & 0xffff;
    let hi = (b * inv + MAGIC).to_bits() << 16;
    f32::from_bits(lo | hi)
}

/// Quantises the first `cin` planes of `plane` elements of the padded copy `xp` in place for the
/// integer tiles and returns the activation scale ([`act_scale`]): afterwards word
/// `k·plane + i` (read as an i32) holds channels 2k and 2k + 1 at element `i`, an odd last
/// channel paired with 0. Words from `⌈cin/2⌉·plane` on keep what they held (the tail's zeros;
/// between the two, f32 bits that only positions the tiles drop ever read).
///
/// In place is safe in order: pair k writes plane k, which (for k ≥ 1) lies below the planes 2k
/// and 2k + 1 it reads and above every plane an earlier pair read; pair 0 reads each element of
/// plane 0 before it writes it.
#[inline(always)]
pub fn quantise_pairs(xp: &mut [f32], cin: usize, plane: usize) -> f32 {
    let xs = &mut xp[..cin * plane];
    let max_bits = xs
        .iter()
        .map(|v| v.to_bits() & 0x7fff_ffff)
        .fold(0u32, u32::max);
    let sx = act_scale(max_bits);
    let inv = 1.0 / sx;
    for k in 0..cin.div_ceil(2) {
        let odd = 2 * k + 1 == cin;
        if k == 0 {
            let (c0, rest) = xs.split_at_mut(plane);
            if odd {
                c0.iter_mut().for_each(|d| *d = pair_word(*d, 0.0, inv));
            } else {
                for (d, &b) in c0.iter_mut().zip(&rest[..plane]) {
                    *d = pair_word(*d, b, inv);
                }
            }
            continue;
        }
        let (dst, src) = xs.split_at_mut(2 * k * plane);
        let dst = &mut dst[k * plane..(k + 1) * plane];
        let a = &src[..plane];
        if odd {
            for (d, &a) in dst.iter_mut().zip(a) {
                *d = pair_word(a, 0.0, inv);
            }
        } else {
            for ((d, &a), &b) in dst.iter_mut().zip(a).zip(&src[plane..2 * plane]) {
                *d = pair_word(a, b, inv);
            }
        }
    }
    sx
}

/// Zero weights standing in for the missing partner of an odd last input channel (one row of
/// 16 per tap), so that the integer tiles' inner loop has no branch for it.
static ZERO_ROWS: [i8; MAX_TAPS * LANES] = [0; MAX_TAPS * LANES];

/// Where the integer tiles read channel pair `kp`'s weights in a panel of the runtime's layout,
/// `[ci][tap][16]`: channel 2kp's rows, and channel 2kp + 1's (or zero rows where 2kp + 1
/// = cin); `taps` rows of 16 from each. Panics past the panel (never, for kp < ⌈cin/2⌉ and a
/// panel of cin·taps·16 weights, which the tiles' [`Ctx::tile_offs`] checked).
///
/// [`Ctx::tile_offs`]: super::Ctx::tile_offs
#[inline(always)]
pub fn pair_rows(w: &[i8], cin: usize, taps: usize, kp: usize) -> (&[i8], &[i8]) {
    let row = taps * LANES;
    let a = &w[2 * kp * row..(2 * kp + 1) * row];
    let b = if 2 * kp + 1 < cin {
        &w[(2 * kp + 1) * row..(2 * kp + 2) * row]
    } else {
        &ZERO_ROWS[..row]
    };
    (a, b)
}
