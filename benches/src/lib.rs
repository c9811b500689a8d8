//! What the bench binaries (`src/bin/`) share.

use wrist_runtime::kernels::{set_path, Path};

/// Forces the kernel path named by `WRIST_KERNEL_PATH` (`portable`, `avx2`, `avx512` or `neon`), if set;
/// exits 2 with a message for an unknown name or a path this machine lacks.
pub fn kernel_path_from_env() {
    let Ok(want) = std::env::var("WRIST_KERNEL_PATH") else {
        return;
    };
    let p = match want.as_str() {
        "portable" => Path::Portable,
        "avx2" => Path::Avx2,
        "avx512" => Path::Avx512,
        "neon" => Path::Neon,
        other => {
            eprintln!("WRIST_KERNEL_PATH={other}: expected portable, avx2, avx512 or neon");
            std::process::exit(2);
        }
    };
    if !set_path(p) {
        eprintln!("this machine lacks the {p:?} kernel path");
        std::process::exit(2);
    }
}
