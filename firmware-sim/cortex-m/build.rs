//! Copies memory.x where cortex-m-rt's link.x finds it, and the signed policy blob named by
//! `WRIST_POLICY_BLOB` into OUT_DIR (src/main.rs links it in with `include_bytes!`); asks the
//! runtime (built for the host) for the blob's planned arena, which sizes the image's static
//! arena (`WRIST_ARENA_BYTES`).
use std::path::PathBuf;

#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct Line([u8; 64]);

fn main() {
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::copy("memory.x", out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=WRIST_POLICY_BLOB");
    let path = std::env::var("WRIST_POLICY_BLOB").unwrap_or_else(|_| {
        panic!("set WRIST_POLICY_BLOB to a signed blob's path (tests/arm/cortex-m.sh makes one)")
    });
    println!("cargo:rerun-if-changed={path}");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    // the runtime reads blobs in place and wants them aligned
    let mut lines = vec![Line([0; 64]); bytes.len().div_ceil(64)];
    // SAFETY: `lines` is `lines.len() * 64` contiguous, initialised bytes
    let buf = unsafe {
        std::slice::from_raw_parts_mut(lines.as_mut_ptr().cast::<u8>(), lines.len() * 64)
    };
    buf[..bytes.len()].copy_from_slice(&bytes);
    let arena = wrist_runtime::Policy::arena_bytes(&buf[..bytes.len()])
        .unwrap_or_else(|e| panic!("{path} is not a policy blob the runtime accepts: {e}"));
    println!("cargo:rustc-env=WRIST_ARENA_BYTES={arena}");
    std::fs::write(out.join("policy.blob"), &bytes).unwrap();
}
