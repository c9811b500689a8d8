//! The choice of instruction set and the one place each kernel is dispatched on it: AVX-512
//! (`x86_avx512`), AVX2+FMA+F16C (`x86_avx2`), NEON (`aarch64_neon`) or portable code. [`path`] picks one at compile
//! time from the enabled target features, or (with the `std` feature) by runtime detection,
//! cached; tests and benches force one with [`set_path`].
#![forbid(unsafe_code)]

#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
use super::aarch64_neon;
use super::gemm::{conv_any_staged, Call, Geom};
use super::padded::PGeom;
use super::simd::Portable;
#[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
use super::x86_avx2;
#[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
use super::x86_avx512;
use super::{act, norm, probe};
use crate::weights::Weights;

/// The instruction set the kernels use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    /// Portable code (compiler-vectorised arrays).
    Portable = 1,
    /// AVX2 + FMA + F16C.
    Avx2 = 2,
    /// AVX-512F.
    Avx512 = 3,
    /// aarch64 NEON (Advanced SIMD).
    Neon = 4,
}

impl Path {
    /// The path named `portable`, `avx2`, `avx512` or `neon` (as `WRIST_KERNEL_PATH` names them
    /// for the benches and tests).
    pub fn from_name(name: &str) -> Option<Path> {
        match name {
            "portable" => Some(Path::Portable),
            "avx2" => Some(Path::Avx2),
            "avx512" => Some(Path::Avx512),
            "neon" => Some(Path::Neon),
            _ => None,
        }
    }

    /// The path's name, as [`Path::from_name`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Path::Portable => "portable",
            Path::Avx2 => "avx2",
            Path::Avx512 => "avx512",
            Path::Neon => "neon",
        }
    }

    /// Whether this machine (and build) can run the path.
    pub fn available(self) -> bool {
        match self {
            Path::Portable => true,
            #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
            Path::Avx2 => x86_avx2::Avx2::new().is_some(),
            #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
            Path::Avx512 => x86_avx512::Avx512::new().is_some(),
            #[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
            Path::Neon => aarch64_neon::Neon::new().is_some(),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }
    fn best() -> Path {
        if Path::Avx512.available() {
            Path::Avx512
        } else if Path::Avx2.available() {
            Path::Avx2
        } else if Path::Neon.available() {
            Path::Neon
        } else {
            Path::Portable
        }
    }
}

#[cfg(any(test, feature = "std"))]
static PATH: core::sync::atomic::AtomicU8 = core::sync::atomic::AtomicU8::new(0);

/// The path the kernels take: the best available, unless [`set_path`] chose another.
#[inline]
pub fn path() -> Path {
    #[cfg(any(test, feature = "std"))]
    {
        use core::sync::atomic::Ordering::Relaxed;
        match PATH.load(Relaxed) {
            1 => Path::Portable,
            2 => Path::Avx2,
            3 => Path::Avx512,
            4 => Path::Neon,
            _ => {
                let p = Path::best();
                PATH.store(p as u8, Relaxed);
                p
            }
        }
    }
    #[cfg(not(any(test, feature = "std")))]
    {
        Path::best()
    }
}

/// Forces a path (for tests and benches); `false` (and no change) when this machine lacks it.
#[cfg(any(test, feature = "std"))]
pub fn set_path(p: Path) -> bool {
    if !p.available() {
        return false;
    }
    PATH.store(p as u8, core::sync::atomic::Ordering::Relaxed);
    true
}

/// Runs one convolution call on the current [`path`] (reported to the calibration probe
/// first, see [`super::probe`]).
pub fn run(c: &Call<'_>, y: &mut [f32]) {
    probe::report(c);
    run_unprobed(c, y)
}

/// [`run`] without the probe report (for callers that reported already).
pub fn run_unprobed(c: &Call<'_>, y: &mut [f32]) {
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.conv(c, y);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.conv(c, y);
            }
        }
        #[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
        Path::Neon => {
            if let Some(t) = aarch64_neon::Neon::new() {
                return t.conv(c, y);
            }
        }
        _ => {}
    }
    // the portable path widens f16/i8 weights at the cost of the multiply-adds they feed:
    // once per map, onto the stack
    conv_any_staged::<Portable, 4>(Portable, c, y)
}

/// The general kernel's view of a padded convolution: a valid (unpadded) convolution of the
/// padded input.
fn padded_view<'c>(xp: &'c [f32], g: &PGeom, wt: &Weights<'c>, b: Option<&'c [f32]>) -> Call<'c> {
    Call {
        x: &xp[g.x0..g.x0 + g.cin * g.plane],
        g: Geom {
            cin: g.cin,
            h: g.plane / g.pitch,
            w: g.pitch,
            kh: g.kh,
            kw: g.kw,
            stride: g.stride,
            pad_h: 0,
            pad_w: 0,
            ho: g.ho,
            wo: g.wo,
        },
        w: *wt,
        wbase: g.wbase,
        panel_stride: g.panel_stride,
        cout: g.cout,
        bias: b,
        out: g.out,
    }
}

/// Runs one padded convolution on the current path (reported to the calibration probe first,
/// as the valid convolution of the padded input that it is; see [`super::probe`]), on the
/// threads [`super::threads::set_threads`] chose (`std` only; one by default), with f32
/// activations (an input the caller keeps: the stem's).
pub fn run_padded(xp: &[f32], g: &PGeom, wt: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    probe::report(&padded_view(xp, g, wt, b));
    run_reported(path(), xp, g, wt, b, None, y)
}

/// Runs the padded convolutions `gs` (one, or the two phases of a transposed conv; all of the
/// same `cin` and `plane`) over a padded copy in the caller's scratch, as [`run_padded`] does,
/// except that with i8 weights on a path with integer tiles ([`i8_integer`]) the copy is
/// quantised in place first (see [`super::padded`]) and the integer tiles run: `xp` then no
/// longer holds the f32 input. Every geometry is reported to the probe before that.
pub fn run_padded_scratch(
    xp: &mut [f32],
    gs: &[PGeom],
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    y: &mut [f32],
) {
    for g in gs {
        probe::report(&padded_view(xp, g, wt, b));
    }
    let Some(g0) = gs.first() else {
        return;
    };
    assert!(
        gs.iter().all(|g| g.cin == g0.cin && g.plane == g0.plane),
        "padded convs over one input: cin and plane"
    );
    // one path for the whole call: the quantised copy needs the integer tiles to the end, even
    // if another thread changes the path meanwhile (tests do)
    let p = path();
    let act = match wt {
        Weights::I8 { .. } if integer_tiles(p) => Some(quantise(xp, g0.cin, g0.plane)),
        _ => None,
    };
    for g in gs {
        run_reported(p, xp, g, wt, b, act, y)
    }
}

/// [`super::padded::quantise_pairs`], vectorised for AVX2 where the integer tiles run.
fn quantise(xp: &mut [f32], cin: usize, plane: usize) -> f32 {
    #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
    if let Some(t) = x86_avx2::Avx2::new() {
        return t.quantise_pairs(xp, cin, plane);
    }
    super::padded::quantise_pairs(xp, cin, plane)
}

#[cfg(any(test, feature = "std"))]
static I8_INTEGER: core::sync::atomic::AtomicBool = core::sync::atomic::AtomicBool::new(true);

/// Turns the integer i8 tiles on (the default) or off (i8 weights then multiply f32
/// activations, widened in registers, as on the paths without integer tiles); returns the
/// previous setting. For tests and benches, like [`set_path`].
#[cfg(any(test, feature = "std"))]
pub fn set_i8_integer(on: bool) -> bool {
    I8_INTEGER.swap(on, core::sync::atomic::Ordering::Relaxed)
}

/// Whether convolutions with i8 weights now run the integer tiles: on the AVX2 path, and on the
/// AVX-512 path where the CPU has AVX-512 VNNI and BW (without them, AVX-512 keeps its f32
/// tiles), unless [`set_i8_integer`] turned them off. The portable and NEON paths have none.
pub fn i8_integer() -> bool {
    integer_tiles(path())
}

/// [`i8_integer`] on path `p`.
fn integer_tiles(p: Path) -> bool {
    #[cfg(any(test, feature = "std"))]
    if !I8_INTEGER.load(core::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    match p {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => x86_avx512::Avx512::new().is_some_and(|t| t.vnni()),
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => x86_avx2::Avx2::new().is_some(),
        _ => false,
    }
}

/// A reported padded convolution on path `p`, split over the threads or on this one; `act` as
/// in [`super::padded::conv_padded_any`].
fn run_reported(
    p: Path,
    xp: &[f32],
    g: &PGeom,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) {
    #[cfg(any(test, feature = "std"))]
    if let Some((pool, n)) = super::threads::active() {
        if run_padded_split(pool, n, p, xp, g, wt, b, act, y) {
            return;
        }
    }
    padded_on_path(p, xp, g, wt, b, act, y)
}

/// One padded convolution on path `p`, on this thread (`act`: only where [`i8_integer`] holds
/// on `p`, so only on a path with integer tiles).
fn padded_on_path(
    p: Path,
    xp: &[f32],
    g: &PGeom,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) {
    match p {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.conv_padded(xp, g, wt, b, act, y);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.conv_padded(xp, g, wt, b, act, y);
            }
        }
        #[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
        Path::Neon => {
            if let Some(t) = aarch64_neon::Neon::new() {
                assert!(act.is_none(), "integer tiles on a path without them");
                return t.conv_padded(xp, g, wt, b, y);
            }
        }
        _ => {}
    }
    assert!(act.is_none(), "integer tiles on a path without them");
    // Other paths: the general kernel on that view.
    run_unprobed(&padded_view(xp, g, wt, b), y);
}

/// MACs below which a padded convolution is not split across threads. Measured on an AMD EPYC
/// (Zen 3, 2 cores, AVX2): the small UNet's convs (at most 1.3 M MACs each) took 0.7 ms per
/// DDIM step on one thread and 1.1 ms split over two; 4 M MACs is about 0.1 ms of one core.
#[cfg(all(not(test), feature = "std"))]
const MIN_SPLIT_MACS: usize = 4_000_000;
/// The unit tests split every conv (their shapes are small).
#[cfg(test)]
const MIN_SPLIT_MACS: usize = 0;

/// Splits one padded convolution's output panels into `n` contiguous ranges, one per thread of
/// `pool`, each written into its own part of `y` (channel c's outputs lie in
/// `[off + c·cstride, off + (c+1)·cstride)` when the last position's offset is below
/// `cstride`, so panel ranges are disjoint slices). `false` (nothing done) when the layout does
/// not allow it or there are too few panels.
#[cfg(any(test, feature = "std"))]
#[allow(clippy::too_many_arguments)]
fn run_padded_split(
    pool: &super::threads::Pool,
    n: usize,
    p: Path,
    xp: &[f32],
    g: &PGeom,
    wt: &Weights<'_>,
    b: Option<&[f32]>,
    act: Option<f32>,
    y: &mut [f32],
) -> bool {
    use super::simd::LANES;
    use super::threads::MAX_THREADS;
    use std::sync::Mutex;
    let panels = g.cout.div_ceil(LANES);
    let n = n.min(panels).min(MAX_THREADS);
    let positions = g.ho * g.wo;
    if n < 2 || positions == 0 || (positions - 1) * g.out.step >= g.out.cstride {
        return false;
    }
    // A small conv runs on this thread: waking the workers costs more than it saves.
    #[allow(clippy::absurd_extreme_comparisons)] // MIN_SPLIT_MACS is 0 in the unit tests
    if g.cout * g.cin * g.taps() * positions < MIN_SPLIT_MACS {
        return false;
    }
    // panel range k: first[k] .. first[k + 1]
    let first: [usize; MAX_THREADS + 1] = core::array::from_fn(|k| panels * k.min(n) / n);
    let start = |k: usize| g.out.off + first[k] * LANES * g.out.cstride;
    // y cut at the first element of each range but the first
    let mut parts: [Mutex<Option<&mut [f32]>>; MAX_THREADS] = Default::default();
    let mut rest = y;
    let mut taken = 0;
    for (k, part) in parts.iter_mut().enumerate().take(n) {
        let end = if k + 1 < n {
            start(k + 1)
        } else {
            taken + rest.len()
        };
        let (mine, tail) = rest.split_at_mut(end - taken);
        *part.get_mut().unwrap_or_else(|e| e.into_inner()) = Some(mine);
        rest = tail;
        taken = end;
    }
    let task = |k: usize| {
        if k >= n {
            return;
        }
        let Some(yk) = parts[k].lock().unwrap_or_else(|e| e.into_inner()).take() else {
            return;
        };
        let (p0, p1) = (first[k], first[k + 1]);
        let c0 = p0 * LANES;
        let sub = PGeom {
            cout: (p1 * LANES).min(g.cout) - c0,
            wbase: g.wbase + p0 * g.panel_stride,
            out: super::gemm::Out {
                off: if k == 0 { g.out.off } else { 0 },
                ..g.out
            },
            ..*g
        };
        let wk = match *wt {
            Weights::I8 { q, scale } => Weights::I8 {
                q,
                scale: &scale[c0..],
            },
            w => w,
        };
        padded_on_path(p, xp, &sub, &wk, b.map(|b| &b[c0..]), act, yk);
    };
    pool.run(&task);
    true
}

/// One Winograd transform ([`super::winograd`]) on the current path.
pub(crate) fn winograd_transform(
    t: super::winograd::Transform<'_>,
    dims: (usize, usize, usize, usize),
    out: &mut [f32],
) {
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(k) = x86_avx512::Avx512::new() {
                return k.winograd(t, dims, out);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(k) = x86_avx2::Avx2::new() {
                return k.winograd(t, dims, out);
            }
        }
        #[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
        Path::Neon => {
            if let Some(k) = aarch64_neon::Neon::new() {
                return k.winograd(t, dims, out);
            }
        }
        _ => {}
    }
    super::winograd::transform_on(Portable, t, dims, out)
}

/// The 36 products of one block of Winograd tiles (1×1 convolutions on the padded kernel of
/// the current path; not reported to the calibration probe, which sees direct convolutions
/// only), each point's written to its own block of `m`; with the `std` executor active and
/// enough work, the points are split into contiguous ranges over its threads (each point's
/// products are the same on any thread: bit-identical to one thread).
pub(crate) fn winograd_products(
    v: &[f32],
    u: &Weights<'_>,
    d: (usize, usize, usize),
    m: &mut [f32],
) {
    use crate::layout::WINOGRAD_POINTS;
    #[cfg(any(test, feature = "std"))]
    if let Some((pool, n)) = super::threads::active() {
        let (cin, cout, nt) = d;
        #[allow(clippy::absurd_extreme_comparisons)] // MIN_SPLIT_MACS is 0 in the unit tests
        let big = WINOGRAD_POINTS * cin * cout * nt >= MIN_SPLIT_MACS;
        let n = n.min(super::threads::MAX_THREADS).min(WINOGRAD_POINTS);
        if n >= 2 && big {
            use std::sync::Mutex;
            let block = nt * cout;
            let first: [usize; super::threads::MAX_THREADS + 1] =
                core::array::from_fn(|k| WINOGRAD_POINTS * k.min(n) / n);
            let mut parts: [Mutex<Option<&mut [f32]>>; super::threads::MAX_THREADS] =
                Default::default();
            let mut rest = &mut m[..WINOGRAD_POINTS * block];
            for (k, part) in parts.iter_mut().enumerate().take(n) {
                let (mine, tail) = rest.split_at_mut((first[k + 1] - first[k]) * block);
                *part.get_mut().unwrap_or_else(|e| e.into_inner()) = Some(mine);
                rest = tail;
            }
            let task = |k: usize| {
                if k >= n {
                    return;
                }
                if let Some(mk) = parts[k].lock().unwrap_or_else(|e| e.into_inner()).take() {
                    products_on_path(v, u, d, first[k]..first[k + 1], mk);
                }
            };
            pool.run(&task);
            return;
        }
    }
    products_on_path(v, u, d, 0..WINOGRAD_POINTS, m)
}

/// Points `xis` of [`winograd_products`] on this thread, into `m` (which starts at point
/// `xis.start`'s block).
fn products_on_path(
    v: &[f32],
    u: &Weights<'_>,
    (cin, cout, nt): (usize, usize, usize),
    xis: core::ops::Range<usize>,
    m: &mut [f32],
) {
    use super::winograd::{point_weights, product_geom};
    let skip = xis.start * nt * cout;
    let p = path();
    for xi in xis {
        let mut g = product_geom(cin, cout, nt, xi);
        g.out.off -= skip;
        let w = point_weights(u, cout, cin, xi);
        padded_on_path(p, v, &g, &w, None, None, m);
    }
}

/// Mish over a slice, in place.
pub fn mish_inplace(x: &mut [f32]) {
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.mish(x);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.mish(x);
            }
        }
        _ => {}
    }
    act::mish_portable(x)
}

/// exp(x − m) in place (the softmax numerators), returning their sum.
pub fn exp_shift_sum(x: &mut [f32], m: f32) -> f32 {
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.exp_shift_sum(x, m);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.exp_shift_sum(x, m);
            }
        }
        _ => {}
    }
    act::exp_shift_sum_portable(x, m)
}

/// GroupNorm in place over `x` laid out (C, L): `groups` groups of C/groups consecutive channels;
/// statistics per group over (C/groups)·L values, biased variance, accumulated in f64 (8 partial
/// sums, two passes); y = (x − μ)·rstd·γ_c + β_c with rstd = 1/√(σ² + eps).
pub fn group_norm(
    x: &mut [f32],
    channels: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
) {
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.group_norm(x, channels, groups, gamma, beta, eps);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.group_norm(x, channels, groups, gamma, beta, eps);
            }
        }
        _ => {}
    }
    norm::group_norm_portable(x, channels, groups, gamma, beta, eps)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each architecture's own path is found where the architecture guarantees it, so the kernel
    /// tests (which skip paths a host lacks) cannot skip it silently.
    #[test]
    fn the_architecture_path_is_available_where_guaranteed() {
        assert!(Path::Portable.available());
        #[cfg(target_arch = "aarch64")]
        {
            assert!(
                Path::Neon.available(),
                "NEON is in aarch64's base architecture"
            );
            assert!(!Path::Avx2.available() && !Path::Avx512.available());
            assert_eq!(Path::best(), Path::Neon);
        }
        #[cfg(target_arch = "x86_64")]
        assert!(!Path::Neon.available());
    }
}
