//! The kernels' instruction set (AVX-512, AVX2, NEON or portable), chosen process-wide.

use wrist_runtime::kernels::{self, Path};

use crate::panic_guard::{guarded, guarded_value};
use crate::status::{code, wrist_status, Fail};

/// The instruction set the kernels use (process-wide: `wrist_set_kernel_path`).
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum wrist_kernel_path {
    /// The best path this CPU has (the default): AVX-512, else AVX2, else NEON, else portable.
    WRIST_KERNEL_AUTO = 0,
    /// Portable code (what a firmware image without target features runs).
    WRIST_KERNEL_PORTABLE = 1,
    /// x86_64 AVX2 + FMA + F16C.
    WRIST_KERNEL_AVX2 = 2,
    /// x86_64 AVX-512F.
    WRIST_KERNEL_AVX512 = 3,
    /// aarch64 NEON.
    WRIST_KERNEL_NEON = 4,
}

/// Chooses the kernels' instruction set, process-wide (every policy, from its next call on;
/// set it before running policies, not while another thread runs one). `WRIST_KERNEL_AUTO`
/// picks the best this CPU has. `WRIST_ERR_UNSUPPORTED` (and no change) for a path this
/// machine or build lacks, `WRIST_ERR_INVALID_ARGUMENT` for a value that is not a
/// `wrist_kernel_path`. The paths agree to rounding only (they fuse multiply-adds and sum
/// in other orders); the portable path gives the bits of a firmware image without target
/// features.
#[no_mangle]
pub extern "C" fn wrist_set_kernel_path(path: i32) -> wrist_status {
    code(guarded("wrist_set_kernel_path", || {
        let p = match path {
            0 => [Path::Avx512, Path::Avx2, Path::Neon, Path::Portable]
                .into_iter()
                .find(|p| p.available())
                .unwrap_or(Path::Portable),
            1 => Path::Portable,
            2 => Path::Avx2,
            3 => Path::Avx512,
            4 => Path::Neon,
            _ => return Err(Fail::Invalid("not a wrist_kernel_path value")),
        };
        if kernels::set_path(p) {
            Ok(())
        } else {
            Err(Fail::Unsupported(path))
        }
    }))
}

/// The kernel path in use.
#[no_mangle]
pub extern "C" fn wrist_get_kernel_path() -> wrist_kernel_path {
    guarded_value(
        wrist_kernel_path::WRIST_KERNEL_PORTABLE,
        || match kernels::path() {
            Path::Portable => wrist_kernel_path::WRIST_KERNEL_PORTABLE,
            Path::Avx2 => wrist_kernel_path::WRIST_KERNEL_AVX2,
            Path::Avx512 => wrist_kernel_path::WRIST_KERNEL_AVX512,
            Path::Neon => wrist_kernel_path::WRIST_KERNEL_NEON,
        },
    )
}
