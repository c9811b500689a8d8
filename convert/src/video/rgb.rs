//! YUV 4:2:0 → RGB24 as libswscale converts LeRobot's frames.

/// A decoded picture converted to RGB24 (HWC).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbFrame {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// H × W × 3 bytes.
    pub rgb: Vec<u8>,
}

/// libswscale's inverse YUV tables (`ff_yuv2rgb_coeffs`, 16-bit fixed point): crv, cbu, cgu,
/// cgv for BT.601 and BT.709.
const BT601: [i64; 4] = [104597, 132201, 25675, 53279];
const BT709: [i64; 4] = [117489, 138438, 13975, 34925];

/// Converts one 8-bit 4:2:0 picture (planes with strides) to RGB24 as libswscale's x86 SIMD
/// `yuv420p` → `rgb24` converter does (the path PyAV and torchcodec take on x86_64): the
/// coefficients of `ff_yuv2rgb_c_init_tables` rounded to 13-bit (`roundToInt16(c · 2¹³)`),
/// Y, U, V scaled by 8 and offset, multiplied with `pmulhw` (the high 16 bits of the product,
/// rounded down), summed, and saturated to 0..255; each chroma sample serves its 2×2 block.
/// Bit-identical to LeRobot 0.6.1's decoded frames on the fixture (`tests/tests/video_dataset.rs`).
#[allow(clippy::too_many_arguments)]
pub fn yuv420_to_rgb(
    y: &[u8],
    y_stride: usize,
    u: &[u8],
    v: &[u8],
    uv_stride: usize,
    width: usize,
    height: usize,
    bt709: bool,
    full_range: bool,
) -> Vec<u8> {
    let [crv, cbu, cgu, cgv] = if bt709 { BT709 } else { BT601 };
    let (mut crv, mut cbu, mut cgu, mut cgv) = (crv, cbu, -cgu, -cgv);
    let (cy, oy) = if full_range {
        // C's integer division truncates toward zero, as Rust's does
        crv = crv * 224 / 255;
        cbu = cbu * 224 / 255;
        cgu = cgu * 224 / 255;
        cgv = cgv * 224 / 255;
        (1i64 << 16, 0i64)
    } else {
        ((1i64 << 16) * 255 / 219, 16i64 << 16)
    };
    let r16 = |x: i64| (x + (1 << 15)) >> 16;
    let (yc, vr, ub, ug, vg, yo) = (
        r16(cy << 13),
        r16(crv << 13),
        r16(cbu << 13),
        r16(cgu << 13),
        r16(cgv << 13),
        r16(oy << 3),
    );
    // pmulhw: the high half of the 32-bit product, rounded down
    let mulhi = |a: i64, b: i64| (a * b) >> 16;
    let mut out = vec![0u8; width * height * 3];
    for r in 0..height {
        for c in 0..width {
            let yy = mulhi(y[r * y_stride + c] as i64 * 8 - yo, yc);
            let ci = (r / 2) * uv_stride + c / 2;
            let (uu, vv) = (u[ci] as i64 * 8 - 1024, v[ci] as i64 * 8 - 1024);
            let o = (r * width + c) * 3;
            out[o] = (yy + mulhi(vv, vr)).clamp(0, 255) as u8;
            out[o + 1] = (yy + mulhi(uu, ug) + mulhi(vv, vg)).clamp(0, 255) as u8;
            out[o + 2] = (yy + mulhi(uu, ub)).clamp(0, 255) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_and_primaries_convert_as_bt601_limited_range() {
        // Y 16 / 235 are black / white; U = V = 128 is grey
        let y = [16u8, 235, 126, 126];
        let (u, v) = ([128u8], [128u8]);
        let rgb = yuv420_to_rgb(&y, 2, &u, &v, 1, 2, 2, false, false);
        assert_eq!(&rgb[..6], &[0, 0, 0, 255, 255, 255]);
        assert_eq!(&rgb[6..9], &[128, 128, 128]);
        // BT.601 red (Y 81, U 90, V 240) comes back near (255, 0, 0); (Y 234, grey) is 253,
        // as libswscale's pmulhw arithmetic rounds down (the exact value is 253.8)
        let rgb = yuv420_to_rgb(&[234; 4], 2, &[128], &[128], 1, 2, 2, false, false);
        assert_eq!(&rgb[..3], &[253, 253, 253]);
        let rgb = yuv420_to_rgb(&[81; 4], 2, &[90], &[240], 1, 2, 2, false, false);
        assert!(
            rgb[0] >= 253 && rgb[1] <= 2 && rgb[2] <= 2,
            "{:?}",
            &rgb[..3]
        );
    }
}
