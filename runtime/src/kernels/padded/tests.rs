//! Unit tests of the padded convolutions: the tile menus, every conv shape on every path and
//! weight type against a naive reference, the integer tiles' quantiser and the padded copy.

use super::*;
use crate::kernels::conv2d::{conv2d_padded, conv2d_prepadded};
use crate::kernels::dispatch::{set_path, Path};
use crate::kernels::testutil::{each_integer_path, each_variant, i8_weights, naive_conv2d};
use crate::kernels::testutil::{test_input, test_weights};
use crate::layout::{conv2d_scratch_len, gathers, handles, padded_len, Conv2dShape};

// the AVX-512 menus (x86_avx512.rs)
const MENU1: [usize; 3] = [4, 8, 12];
const MENU2: [usize; 3] = [4, 6, 8];
const MENU3: [usize; 2] = [4, 6];

#[test]
fn menu_choice_minimises_computed_positions() {
    assert_eq!(pick(&MENU2, 8), 8);
    assert_eq!(pick(&MENU3, 12), 6);
    // flat line of a 6×6 map: 5·8 + 6 = 46 positions: 7 runs of 6 + one of 4
    assert_eq!(pick(&MENU3, 46), 6);
    // 3×3 map: 13 positions, 8 + 6 computed with two panels
    assert_eq!(pick(&MENU2, 13), 8);
    assert_eq!(fit(&MENU3, 5), 6);
    // a 6×6 map with pad 1: flat 46 positions in 8 runs, by rows 36 in 6
    assert_eq!(line_cost(&MENU3, 5 * 8 + 6), (46, 8));
    assert_eq!(line_cost(&MENU3, 6), (6, 1));
    // a 21×21 map: flat 484 in 81, by rows 21 × 22 = 462 in 84 (fewer positions)
    assert_eq!(line_cost(&MENU3, 20 * 23 + 21), (484, 81));
    assert_eq!(line_cost(&MENU3, 21), (22, 4));
    assert_eq!(fit(&MENU1, 9), 12);
}

/// The trunk's conv kinds on small maps that `conv2d_padded` handles: odd sizes, cout not a
/// multiple of 16 (odd and even panel counts), odd and even cin, every kernel, stride and
/// padding of the trunk, 3×3 output maps (the block tile).
fn trunk_test_shapes() -> std::vec::Vec<Conv2dShape> {
    let mut v = std::vec::Vec::new();
    for (cin, h, w, cout) in [
        (3, 9, 11, 3),
        (5, 13, 7, 21),
        (2, 20, 23, 48),
        (4, 3, 3, 33),
        (6, 1, 1, 32),
        (3, 2, 5, 16),
        (1, 6, 6, 16),
        (7, 21, 21, 64),
        (3, 6, 6, 48),
        (2, 5, 6, 17),
        (3, 17, 14, 64),
    ] {
        for (k, stride, pad) in [(3, 1, 1), (3, 2, 1), (7, 2, 3), (1, 2, 0), (1, 1, 0)] {
            let s = Conv2dShape {
                cin,
                h,
                w,
                cout,
                k,
                stride,
                pad,
            };
            if handles(&s) {
                v.push(s);
            }
        }
    }
    v
}

#[test]
fn every_path_and_type_matches_naive() {
    for s in trunk_test_shapes() {
        let Conv2dShape {
            cin,
            h,
            w,
            cout,
            k,
            pad,
            ..
        } = s;
        let x = test_input(cin * h * w);
        let wt = test_weights(cout * cin * k * k);
        let b: std::vec::Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
        let what = std::format!("conv2d_padded {s:?}");
        each_variant(&what, &wt, &[cout, cin, k, k], 0, |wv, wl| {
            // NaN-filled scratch and output: every element must be written
            let mut scratch = std::vec![f32::NAN; conv2d_scratch_len(&s)];
            let mut y = std::vec![f32::NAN; s.out_len()];
            conv2d_padded(&x, s, wv, Some(&b), &mut scratch, &mut y);
            let want = naive_conv2d(&x, s, wl, Some(&b));
            if !gathers(&s) {
                // the same input, padded by the caller
                let mut xp = std::vec![f32::NAN; padded_len(cin, h, w, pad)];
                pad_into(&x, cin, h, w, pad, pad, &mut xp);
                let mut y2 = std::vec![f32::NAN; s.out_len()];
                conv2d_prepadded(&xp, s, wv, Some(&b), &mut y2);
                assert_eq!(y, y2, "{what}: prepadded input");
            }
            (y, want)
        });
    }
}

#[test]
fn threads_give_the_same_bits() {
    use crate::kernels::threads::set_threads;
    // panel counts 1..4 over 2 and 3 threads (uneven splits, fewer panels than threads)
    for (cin, h, w, cout, k, stride, pad) in [
        (5, 13, 7, 21, 3, 1, 1),
        (3, 9, 11, 48, 3, 2, 1),
        (4, 3, 3, 33, 3, 1, 1),
        (7, 21, 21, 64, 7, 2, 3),
        (3, 6, 6, 16, 1, 2, 0),
    ] {
        let s = Conv2dShape {
            cin,
            h,
            w,
            cout,
            k,
            stride,
            pad,
        };
        if !handles(&s) {
            continue;
        }
        let x = test_input(cin * h * w);
        let wt = test_weights(cout * cin * k * k);
        let b: std::vec::Vec<f32> = (0..cout).map(|i| i as f32 * 0.1 - 0.2).collect();
        let what = std::format!("threads {s:?}");
        each_variant(&what, &wt, &[cout, cin, k, k], 0, |wv, wl| {
            let run = |t: usize| {
                assert_eq!(set_threads(t), t);
                let mut scratch = std::vec![f32::NAN; conv2d_scratch_len(&s)];
                let mut y = std::vec![f32::NAN; s.out_len()];
                conv2d_padded(&x, s, wv, Some(&b), &mut scratch, &mut y);
                y
            };
            let one = run(1);
            for t in [3, 2] {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
                assert_eq!(bits(&run(t)), bits(&one), "{what}: {t} threads");
            }
            set_threads(1);
            (one, naive_conv2d(&x, s, wl, Some(&b)))
        });
    }
}

/// conv2d_padded on fresh NaN scratch and output.
fn run_conv(x: &[f32], s: Conv2dShape, wt: &Weights<'_>, b: &[f32]) -> std::vec::Vec<f32> {
    let mut scratch = std::vec![f32::NAN; conv2d_scratch_len(&s)];
    let mut y = std::vec![f32::NAN; s.out_len()];
    conv2d_padded(x, s, wt, Some(b), &mut scratch, &mut y);
    y
}

/// The elements a conv reads (the gathered ones for a 1×1 stride-2 conv).
fn seen(x: &[f32], s: &Conv2dShape) -> std::vec::Vec<f32> {
    if !gathers(s) {
        return x.to_vec();
    }
    let (ho, wo) = s.out_hw();
    let mut v = std::vec::Vec::new();
    for c in 0..s.cin {
        for oy in 0..ho {
            for ox in 0..wo {
                v.push(x[(c * s.h + 2 * oy) * s.w + 2 * ox]);
            }
        }
    }
    v
}

/// The integer tiles on one shape; returns the paths that ran them.
fn integer_case(s: Conv2dShape, x: &[f32], w: &[f32], what: &str) -> usize {
    let b: std::vec::Vec<f32> = (0..s.cout).map(|i| i as f32 * 0.1 - 0.2).collect();
    each_integer_path(
        what,
        w,
        &[s.cout, s.cin, s.k, s.k],
        0,
        x,
        &seen(x, &s),
        |wt, x| run_conv(x, s, wt, &b),
        |x, wl| naive_conv2d(x, s, wl, Some(&b)),
    )
}

#[test]
fn integer_tiles_match_naive_on_their_rounded_input() {
    let mut ran = 0;
    for s in trunk_test_shapes() {
        let x = test_input(s.cin * s.h * s.w);
        let wt = test_weights(s.cout * s.cin * s.k * s.k);
        ran += integer_case(s, &x, &wt, &std::format!("integer conv2d {s:?}"));
    }
    std::println!("integer conv2d: {ran} shape × path runs");
}

#[test]
fn integer_sums_move_to_f32_before_they_overflow() {
    // every activation and weight at its largest magnitude, one sign: each pair adds
    // 2·127·32767 to an i32 sum. 1×1: 300 pairs against the 256 an i32 holds; 3×3: 32
    // pairs (a 5×5 map, a 3×3 map, stride 2) against 28; 7×7: 8 against 5.
    for (cin, h, k, stride, pad) in [
        (600, 2, 1, 1, 0),
        (64, 5, 3, 1, 1),
        (64, 3, 3, 1, 1),
        (64, 5, 3, 2, 1),
        (16, 9, 7, 2, 3),
    ] {
        let s = Conv2dShape {
            cin,
            h,
            w: h,
            cout: 16,
            k,
            stride,
            pad,
        };
        let x = std::vec![-0.8f32; cin * h * h];
        let w = std::vec![0.25f32; 16 * cin * k * k];
        let what = std::format!("integer flush {s:?}");
        integer_case(s, &x, &w, &what);
    }
}

#[test]
fn integer_tiles_round_an_outlier_s_neighbours_to_zero() {
    // one scale for the whole input: next to one value of 1000, the others (≤ 0.008 here)
    // round to 0; the integer result matches naive on that rounded input (checked by
    // `each_integer_path`), so it is not the f32-activation result
    let s = Conv2dShape {
        cin: 4,
        h: 6,
        w: 6,
        cout: 16,
        k: 3,
        stride: 1,
        pad: 1,
    };
    let mut x: std::vec::Vec<f32> = test_input(4 * 36).iter().map(|v| v * 0.01).collect();
    x[0] = 1000.0;
    let w = test_weights(16 * 4 * 9);
    if integer_case(s, &x, &w, "integer conv2d with an outlier") == 0 {
        return;
    }
    let _g = crate::kernels::testutil::LOCK
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let (q, scale, _) = i8_weights(&w, &[16, 4, 3, 3], 0);
    let wt = Weights::I8 {
        q: &q,
        scale: &scale,
    };
    let b = [0.0f32; 16];
    let yi = run_conv(&x, s, &wt, &b);
    let was = crate::kernels::set_i8_integer(false);
    let yf = run_conv(&x, s, &wt, &b);
    crate::kernels::set_i8_integer(was);
    let far = yi
        .iter()
        .zip(&yf)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(
        far > 1e-3,
        "the integer tiles did not run: largest difference {far}"
    );
}

#[test]
fn integer_tiles_turn_a_nan_or_infinity_into_nan_outputs() {
    let s = Conv2dShape {
        cin: 5,
        h: 7,
        w: 7,
        cout: 20,
        k: 3,
        stride: 1,
        pad: 1,
    };
    let w = test_weights(20 * 5 * 9);
    let (q, scale, _) = i8_weights(&w, &[20, 5, 3, 3], 0);
    let wt = Weights::I8 {
        q: &q,
        scale: &scale,
    };
    let b = [0.5f32; 20];
    let _g = crate::kernels::testutil::LOCK
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    for p in [Path::Avx2, Path::Avx512] {
        if !set_path(p) || !crate::kernels::i8_integer() {
            continue;
        }
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut x = test_input(5 * 49);
            x[100] = bad;
            let y = run_conv(&x, s, &wt, &b);
            assert!(y.iter().all(|v| v.is_nan()), "{p:?}, input {bad}: {y:?}");
        }
    }
    crate::kernels::testutil::best_path();
}

#[test]
fn quantise_pairs_packs_two_channels_per_word_in_place() {
    // 3 channels of a 2×2 plane (odd: the last pairs with 0), then a tail
    let mut xp: std::vec::Vec<f32> = std::vec![
        1.0, -2.0, 0.5, 0.0, //
        4.0, -4.0, 0.25, 3.0, //
        -1.0, 2.0, 0.0, -0.5, //
        0.0, 0.0,
    ];
    let sx = quantise_pairs(&mut xp, 3, 4);
    assert_eq!(sx, 4.0 / 32767.0);
    let q = |v: f32| (v / sx).round() as i32;
    let word = |lo: f32, hi: f32| ((q(lo) as u32 & 0xffff) | ((q(hi) as u32) << 16)) as i32;
    let words: std::vec::Vec<i32> = xp.iter().map(|v| v.to_bits() as i32).collect();
    assert_eq!(
        &words[..8],
        &[
            word(1.0, 4.0),
            word(-2.0, -4.0),
            word(0.5, 0.25),
            word(0.0, 3.0),
            word(-1.0, 0.0),
            word(2.0, 0.0),
            word(0.0, 0.0),
            word(-0.5, 0.0),
        ]
    );
    assert_eq!(words[0] as i16, 8192);
    assert_eq!(words[1] >> 16, -32767);
    // the third plane keeps its f32 values; the tail its zeros
    assert_eq!(&xp[8..], &[-1.0, 2.0, 0.0, -0.5, 0.0, 0.0]);
    assert_eq!(act_scale(0), 1.0);
    assert!(act_scale(f32::NAN.to_bits()).is_nan());
    assert!(act_scale(f32::INFINITY.to_bits()).is_nan());
    // ties to even
    assert_eq!(
        [2.5, -3.5, -0.5, 32767.0, -32767.0].map(|v| quantise_one(v, 1.0)),
        [2, -4, 0, 32767, -32767]
    );
}

#[test]
fn pad_into_writes_border_interior_and_tail() {
    let x: std::vec::Vec<f32> = (0..2 * 2 * 3).map(|i| i as f32 + 1.0).collect();
    let mut xp = std::vec![f32::NAN; padded_len(2, 2, 3, 1)];
    pad_into(&x, 2, 2, 3, 1, 1, &mut xp);
    #[rustfmt::skip]
    let plane0 = [
        0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 1.0, 2.0, 3.0, 0.0,
        0.0, 4.0, 5.0, 6.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    assert_eq!(&xp[..20], &plane0);
    assert_eq!(&xp[20..26], &[0.0; 6]);
    assert_eq!(&xp[26..29], &[7.0, 8.0, 9.0]);
    assert_eq!(&xp[29..31], &[0.0; 2]);
    assert_eq!(&xp[31..34], &[10.0, 11.0, 12.0]);
    assert!(xp[40..].iter().all(|&v| v == 0.0), "tail");
}
