//! Unit tests of the implicit-GEMM micro-kernel against a naive reference, on every path and
//! weight type.

use super::*;
use crate::kernels::dispatch::{path, run_unprobed, set_path, Path};
use std::vec::Vec;

/// Values of every sign and magnitude, fixed by `seed`.
fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2_654_435_761).max(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s % 20_001) as f32 / 10_000.0 - 1.0
        })
        .collect()
}

/// f16 or i8 weights as the f32 values they stand for.
fn widened(w: &Weights<'_>) -> Vec<f32> {
    match *w {
        Weights::F32(w) => w.to_vec(),
        Weights::F16(w) => w
            .iter()
            .map(|&h| half::f16::from_bits(h).to_f32())
            .collect(),
        Weights::I8 { q, .. } => q.iter().map(|&v| v as f32).collect(),
    }
}

/// On the portable path (which stages f16 and i8 weights), through the dispatch, so the
/// test compiles no kernel of its own.
#[test]
fn staged_weights_give_conv_bits() {
    let _g = crate::kernels::testutil::LOCK
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let before = path();
    assert!(set_path(Path::Portable));
    // (cin, h, w, kh, kw, stride, pad_h, pad_w, cout, out step): several channel blocks
    // (cin·k² ≫ STAGE/16), one block, a single tile, short rows (2 and 4 panels per
    // tile), several rows per tile, stride 2 and 3, a 7×7 stem window, a 1-D conv, a
    // transposed phase's strided output, a linear layer, partial last panels, a 7×7 window
    // on a single tile of two panels, a 23×23 one too big for the stage (529 taps > STAGE/16)
    let shapes: [[usize; 10]; 13] = [
        [150, 9, 9, 3, 3, 1, 0, 0, 48, 1],
        [5, 12, 13, 3, 3, 2, 1, 1, 21, 1],
        [130, 1, 20, 1, 5, 1, 0, 2, 40, 1],
        [64, 1, 8, 1, 5, 1, 0, 2, 70, 2],
        [33, 1, 4, 1, 5, 1, 0, 2, 16, 1],
        [40, 5, 5, 3, 3, 1, 1, 1, 64, 1],
        [24, 4, 4, 1, 1, 1, 0, 0, 33, 1],
        [3, 20, 20, 7, 7, 2, 3, 3, 16, 1],
        [9, 10, 10, 3, 3, 3, 1, 1, 17, 1],
        [300, 1, 1, 1, 1, 1, 0, 0, 48, 1],
        [200, 3, 3, 3, 3, 1, 1, 1, 20, 1],
        [3, 7, 2, 7, 7, 1, 0, 3, 40, 1],
        [2, 26, 26, 23, 23, 1, 11, 11, 20, 1],
    ];
    assert!(
        shapes[0][0] * 9 * LANES > 2 * STAGE && 23 * 23 * LANES > STAGE,
        "the shapes no longer reach several blocks and the slow path"
    );
    for (i, &[cin, h, w, kh, kw, stride, pad_h, pad_w, cout, step]) in shapes.iter().enumerate() {
        let ho = (h + 2 * pad_h - kh) / stride + 1;
        let wo = (w + 2 * pad_w - kw) / stride + 1;
        let g = Geom {
            cin,
            h,
            w,
            kh,
            kw,
            stride,
            pad_h,
            pad_w,
            ho,
            wo,
        };
        let panels = cout.div_ceil(LANES);
        let r = g.reduce() * LANES;
        let x = values(cin * h * w, i as u32 + 1);
        let wf = values(panels * r + 7, i as u32 + 100);
        let w16: Vec<u16> = wf
            .iter()
            .map(|&v| half::f16::from_f32(v).to_bits())
            .collect();
        let w8: Vec<i8> = wf.iter().map(|&v| (v * 127.0) as i8).collect();
        let scale = std::vec![1.0f32; panels * LANES];
        let bias = values(cout, i as u32 + 300);
        let out = Out {
            off: 3,
            cstride: ho * wo * step + 1,
            step,
        };
        for wt in [
            Weights::F16(&w16),
            Weights::I8 {
                q: &w8,
                scale: &scale,
            },
        ] {
            let call = |w| Call {
                x: &x,
                g,
                w,
                wbase: 7,
                panel_stride: r,
                cout,
                bias: Some(&bias),
                out,
            };
            let n = out.off + cout * out.cstride;
            // the elements no output owns must stay as they were
            let mut want = values(n, 999);
            let mut got = want.clone();
            // the reference: the same weights widened beforehand, f32, the whole reduction
            // in one sweep (i8 with unit scales: acc·1 + bias is acc + bias exactly)
            let wide = widened(&wt);
            run_unprobed(&call(Weights::F32(&wide)), &mut want);
            run_unprobed(&call(wt), &mut got);
            let same = want
                .iter()
                .zip(&got)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "shape {i} ({g:?}, cout {cout}): staged differs");
        }
    }
    set_path(before);
}
