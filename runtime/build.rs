//! Which x86 kernel paths can be reached in this build, as cfgs the kernels read:
//! `wrist_avx2` / `wrist_avx512` on x86_64 when the `std` feature is on (runtime detection) or
//! the path's target features are enabled at compile time. A no_std build without them (the
//! firmware image) compiles only the portable kernels, since nothing could select the others.
use std::env;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(wrist_avx2)");
    println!("cargo::rustc-check-cfg=cfg(wrist_avx512)");
    println!("cargo::rerun-if-changed=build.rs");
    let arch = env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    if arch != "x86_64" {
        return;
    }
    let features = env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default();
    let has = |f: &str| features.split(',').any(|x| x == f);
    let std = env::var_os("CARGO_FEATURE_STD").is_some();
    if std || (has("avx2") && has("fma") && has("f16c")) {
        println!("cargo::rustc-cfg=wrist_avx2");
    }
    if std || has("avx512f") {
        println!("cargo::rustc-cfg=wrist_avx512");
    }
}
