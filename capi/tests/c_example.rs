//! examples/c/run_blob.c, compiled with the system C compiler (`$CC`, else `cc`) against the
//! `libwrist_capi.a` this cargo run built, prints the same action and chunk bits as the Rust
//! runtime on the same inputs and kernel path: on the portable path (where they are also
//! `wrist_tests::firmware_actions`' lines, the firmware images' bits) and on the best path this
//! CPU has.
//!
//! One test in this file: the kernel path is process-wide, and the Rust reference sets it.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use wrist_runtime::kernels::{set_path, Path as KernelPath};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The static library cargo built for this test run: `cargo test` builds the lib target with
/// every crate type into target/<profile>/deps (beside this test executable; `cargo build`
/// also copies it up to target/<profile>/).
fn static_lib() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps folder");
    let candidates = [
        deps.join("libwrist_capi.a"),
        deps.parent()
            .map(|p| p.join("libwrist_capi.a"))
            .unwrap_or_default(),
    ];
    let lib = candidates
        .iter()
        .find(|p| p.is_file())
        .unwrap_or_else(|| panic!("libwrist_capi.a not found at {candidates:?}"))
        .clone();
    // Built after the last change of the API source, i.e. by this cargo run (or a later one).
    let mtime = |p: &Path| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .expect("mtime")
    };
    let src_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for src in std::fs::read_dir(&src_dir).expect("capi/src") {
        let src = src.expect("capi/src entry").path();
        assert!(
            mtime(&lib) >= mtime(&src),
            "{} is older than {}: not the library of this build",
            lib.display(),
            src.display()
        );
    }
    lib
}

/// Compiles run_blob.c into `dir`.
fn build_example(dir: &Path) -> PathBuf {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let exe = dir.join("run_blob");
    let lib = static_lib();
    let out = Command::new(&cc)
        .args([
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-I",
        ])
        .arg(root().join("capi/include"))
        .arg(root().join("examples/c/run_blob.c"))
        .arg(&lib)
        .args(["-lpthread", "-ldl", "-lm", "-o"])
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("running {cc} (a C compiler is needed): {e}"));
    assert!(
        out.status.success(),
        "{cc} run_blob.c {}:\n{}{}",
        lib.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Runs the example on `blob` with WRIST_KERNEL_PATH=`path`: its stdout lines.
fn run_example(exe: &Path, blob: &Path, path: &str) -> Vec<String> {
    let out = Command::new(exe)
        .arg(blob)
        .env("WRIST_KERNEL_PATH", path)
        .output()
        .expect("running run_blob");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "run_blob {} ({path}) failed:\n{stdout}{}",
        blob.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    stdout.lines().map(str::to_string).collect()
}

fn name(p: KernelPath) -> &'static str {
    match p {
        KernelPath::Portable => "portable",
        KernelPath::Avx2 => "avx2",
        KernelPath::Avx512 => "avx512",
        KernelPath::Neon => "neon",
    }
}

#[test]
fn c_example_prints_the_rust_runtimes_bits() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = build_example(tmp.path());
    let bytes = common::blob();
    let blob = tmp.path().join("tiny.blob");
    std::fs::write(&blob, bytes).unwrap();
    let firmware = wrist_tests::firmware_actions(bytes);
    let best = [KernelPath::Avx512, KernelPath::Avx2, KernelPath::Neon]
        .into_iter()
        .find(|p| p.available())
        .unwrap_or(KernelPath::Portable);
    let mut paths = vec![KernelPath::Portable];
    if best != KernelPath::Portable {
        paths.push(best);
    }
    // A second model: no camera, an environment state (the env-state-only golden case).
    let case = wrist_tests::materialize("env-state-only").expect("fixture rebuilds");
    let conv = wrist_convert::convert_dir(
        &case.model_dir(),
        &wrist_convert::ConvertOptions {
            ddim_steps: Some(10),
            ..Default::default()
        },
    )
    .expect("converts");
    let env_blob = tmp.path().join("env-state-only.blob");
    std::fs::write(&env_blob, &conv.blob).unwrap();
    for path in paths {
        check(&exe, &blob, bytes, path, Some(&firmware));
        check(&exe, &env_blob, &conv.blob, path, None);
    }
}

/// Runs the example on `blob` (`bytes`) on `path` and compares its lines with the Rust
/// runtime's (and, given, with the firmware lines).
fn check(exe: &Path, blob: &Path, bytes: &[u8], path: KernelPath, firmware: Option<&[String]>) {
    {
        let lines = run_example(exe, blob, name(path));
        println!("{}", lines.join("\n"));
        assert!(
            lines[0].ends_with(&format!("kernel path {}", name(path))),
            "{}",
            lines[0]
        );
        assert!(set_path(path));
        let want = common::rust_lines(bytes);
        let d = common::load(bytes, common::Load::Plain)
            .expect("loads")
            .dims;
        // the noise: C's sinf against the libm crate's, bit for bit
        let noise: String = common::noise(&d)
            .iter()
            .map(|v| format!(" {:08x}", v.to_bits()))
            .collect();
        assert_eq!(lines[2], format!("noise{noise}"), "C sinf vs libm::sinf");
        let got: Vec<String> = lines
            .iter()
            .filter(|l| l.starts_with("action ") || l.starts_with("chunk "))
            .cloned()
            .collect();
        assert_eq!(
            lines[1],
            format!(
                "dims state {} env {} action {} cameras {} frame {}x{} horizon {} obs {} act {}",
                d.state_dim,
                d.env_state_dim,
                d.action_dim,
                d.n_cameras,
                d.image_height,
                d.image_width,
                d.horizon,
                d.n_obs_steps,
                d.n_action_steps
            )
        );
        assert_eq!(got.len(), d.n_action_steps + 1 + 2);
        assert_eq!(got, want, "C example vs Rust runtime on the {path:?} path");
        if let (KernelPath::Portable, Some(firmware)) = (path, firmware) {
            assert_eq!(
                got[..=d.n_action_steps],
                firmware[..],
                "portable path vs wrist_tests::firmware_actions"
            );
        }
        let bad = lines.last().unwrap();
        assert_eq!(
            *bad,
            format!(
                "bad input: wrong input or output size: state: expected {} elements, got {}",
                d.state_dim,
                d.state_dim + 1
            )
        );
        println!(
            "{} on {path:?} ({} camera(s), env state {}): {} action lines and 2 chunk lines of run_blob.c identical to the Rust runtime's{}",
            blob.file_name().unwrap().to_string_lossy(),
            d.n_cameras,
            d.env_state_dim,
            d.n_action_steps + 1,
            if path == KernelPath::Portable && firmware.is_some() {
                " and to wrist_tests::firmware_actions'"
            } else {
                ""
            }
        );
    }
}
