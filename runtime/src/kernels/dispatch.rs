//! The choice of instruction set and the one place each kernel is dispatched on it: AVX-512
//! (`x86_avx512`), AVX2+FMA+F16C (`x86_avx2`), NEON (`aarch64_neon`) or portable code. [`path`] picks one at compile
//! time from the enabled target features, or (with the `std` feature) by runtime detection,
//! cached; tests and benches force one with [`set_path`].
#![forbid(unsafe_code)]

#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
use super::aarch64_neon;
use super::gemm::{conv_any, Call, Geom};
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
    conv_any::<Portable, 4>(Portable, c, y)
}

/// Runs one padded convolution on the current path (reported to the calibration probe first,
/// as the valid convolution of the padded input that it is; see [`super::probe`]).
pub fn run_padded(xp: &[f32], g: &PGeom, wt: &Weights<'_>, b: Option<&[f32]>, y: &mut [f32]) {
    // The general kernel's view: a valid (unpadded) convolution of the padded input.
    let call = Call {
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
    };
    probe::report(&call);
    match path() {
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx512)))]
        Path::Avx512 => {
            if let Some(t) = x86_avx512::Avx512::new() {
                return t.conv_padded(xp, g, wt, b, y);
            }
        }
        #[cfg(all(target_arch = "x86_64", any(test, wrist_avx2)))]
        Path::Avx2 => {
            if let Some(t) = x86_avx2::Avx2::new() {
                return t.conv_padded(xp, g, wt, b, y);
            }
        }
        #[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
        Path::Neon => {
            if let Some(t) = aarch64_neon::Neon::new() {
                return t.conv_padded(xp, g, wt, b, y);
            }
        }
        _ => {}
    }
    // Other paths: the general kernel on that view.
    run_unprobed(&call, y);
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
