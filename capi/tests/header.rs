//! The committed header, `capi/include/wrist.h`, is what cbindgen makes of `capi/src/lib.rs`
//! with `capi/cbindgen.toml` (byte for byte), and it compiles as C99 and as C++.
//!
//! Regenerate it after changing the API: `WRIST_BLESS=1 cargo test -p wrist-capi --test header`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn capi_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The header cbindgen generates now (from the one source file: no `cargo metadata` run).
fn generate() -> Vec<u8> {
    let dir = capi_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut out);
    out
}

#[test]
fn committed_header_matches_cbindgen_output() {
    let path = capi_dir().join("include/wrist.h");
    let fresh = generate();
    if std::env::var_os("WRIST_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("writing include/wrist.h");
        println!("wrote {}", path.display());
        return;
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    if committed != fresh {
        let first = committed
            .iter()
            .zip(&fresh)
            .position(|(a, b)| a != b)
            .unwrap_or(committed.len().min(fresh.len()));
        let line = fresh[..first].iter().filter(|&&b| b == b'\n').count() + 1;
        panic!(
            "capi/include/wrist.h is out of date with capi/src/lib.rs (first difference on line {line}; \
             {} bytes committed, {} generated). Regenerate it: WRIST_BLESS=1 cargo test -p wrist-capi --test header",
            committed.len(),
            fresh.len()
        );
    }
}

/// `$CC` (or `cc`) and `$CXX` (or `c++`).
fn compiler(var: &str, default: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| default.to_string())
}

fn compile(cmd: &str, args: &[&str], src: &Path) {
    let include = capi_dir().join("include");
    let out = Command::new(cmd)
        .args(args)
        .arg("-I")
        .arg(&include)
        .arg("-fsyntax-only")
        .arg(src)
        .output()
        .unwrap_or_else(|e| panic!("running {cmd} (a C/C++ compiler is needed): {e}"));
    assert!(
        out.status.success(),
        "{cmd} {args:?} {}:\n{}{}",
        src.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn header_compiles_as_c99_and_cxx() {
    let tmp = tempfile::tempdir().unwrap();
    let src = "#include \"wrist.h\"\n\
               int main(void) {\n\
               \x20   wrist_dims d;\n\
               \x20   wrist_status s = WRIST_OK;\n\
               \x20   (void)d; (void)s;\n\
               \x20   return (int)wrist_policy_storage_size() == 0;\n\
               }\n";
    let c = tmp.path().join("h.c");
    std::fs::write(&c, src).unwrap();
    let cpp = tmp.path().join("h.cpp");
    std::fs::write(&cpp, src).unwrap();
    compile(
        &compiler("CC", "cc"),
        &["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"],
        &c,
    );
    compile(
        &compiler("CXX", "c++"),
        &["-std=c++11", "-pedantic", "-Wall", "-Wextra", "-Werror"],
        &cpp,
    );
}
