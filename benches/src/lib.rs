//! What the bench binaries (`src/bin/`) and examples share.

use std::time::Instant;
use wrist_runtime::kernels::{set_path, Path};
use wrist_runtime::layout::Conv2dShape;

/// Forces the kernel path named by `WRIST_KERNEL_PATH` (`portable`, `avx2`, `avx512` or `neon`), if set;
/// exits 2 with a message for an unknown name or a path this machine lacks.
pub fn kernel_path_from_env() {
    let Ok(want) = std::env::var("WRIST_KERNEL_PATH") else {
        return;
    };
    let Some(p) = Path::from_name(&want) else {
        eprintln!("WRIST_KERNEL_PATH={want}: expected portable, avx2, avx512 or neon");
        std::process::exit(2);
    };
    if !set_path(p) {
        eprintln!("this machine lacks the {p:?} kernel path");
        std::process::exit(2);
    }
}

/// One call's time, µs.
pub fn time_us(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e6
}

/// The ResNet18 trunk's 3×3 stride-1 convolutions at the 84×84 crop: (channels, map side).
pub const TRUNK_3X3: [(usize, usize); 4] = [(64, 21), (128, 11), (256, 6), (512, 3)];

/// One of [`TRUNK_3X3`] as a shape (c → c channels, padding 1) and a deterministic input in
/// [−0.5, 0.5).
pub fn trunk_conv(c: usize, hw: usize) -> (Conv2dShape, Vec<f32>) {
    let s = Conv2dShape {
        cin: c,
        h: hw,
        w: hw,
        cout: c,
        k: 3,
        stride: 1,
        pad: 1,
    };
    let x = (0..c * hw * hw)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    (s, x)
}
