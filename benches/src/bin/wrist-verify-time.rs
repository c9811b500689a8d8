//! `wrist-verify-time`: what checking a blob costs on this machine, single-threaded.
//!
//! ```text
//! wrist-verify-time BLOB... [--runs 5]
//! ```
//!
//! For each blob (signed in memory with a fixed key when it is not signed already), the median of
//! `runs` runs of:
//! * `verify_trusted`: the signature check a device makes before loading (SHA-512 over every byte
//!   in place, then one Ed25519 verification);
//! * `Blob::parse`: framing, CRC-32, header and tensor table (what every load does);
//! * `Policy::new_trusted`: both, plus binding the tensors.
//!
//! The memory the checks use beyond the blob is the hash state on the stack: no buffer, no heap
//! (the runtime has none); `verify_trusted` streams the blob through SHA-512 in place.

use std::time::Instant;
use wrist_convert::sign::{sign_blob, SignMeta, SigningKey};
use wrist_convert::AlignedBytes;
use wrist_runtime::blob::{framing, verify_trusted, Blob, Trust};
use wrist_runtime::Policy;

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let mut runs = 5usize;
    let mut paths = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--runs" {
            runs = args.next().and_then(|v| v.parse().ok()).expect("--runs N");
        } else {
            paths.push(a);
        }
    }
    if paths.is_empty() {
        eprintln!("usage: wrist-verify-time BLOB... [--runs 5]");
        std::process::exit(2);
    }
    let key = SigningKey::from_seed([0x5e; 32], "bench key").expect("non-zero seed");
    println!("| blob | bytes | verify_trusted (SHA-512 + Ed25519) | GB/s | Blob::parse (CRC-32 + header) | Policy::new_trusted |");
    println!("|---|---|---|---|---|---|");
    for p in &paths {
        let raw = std::fs::read(p).unwrap_or_else(|e| panic!("{p}: {e}"));
        let signed = match framing(&raw) {
            Ok(f) if f.signature.is_some() => raw,
            _ => sign_blob(&raw, &key, &SignMeta::new(1, None).expect("meta"))
                .unwrap_or_else(|e| panic!("{p}: {e}")),
        };
        let b = AlignedBytes::from_slice(&signed);
        let bytes = b.as_slice();
        let signer = framing(bytes).unwrap().signature.unwrap().signer;
        let keys = [signer];
        let trusted = Trust::keys(&keys);
        let v = median_ms(
            || {
                verify_trusted(std::hint::black_box(bytes), &trusted).expect("verifies");
            },
            runs,
        );
        let parse = median_ms(
            || {
                Blob::parse(std::hint::black_box(bytes)).expect("parses");
            },
            runs,
        );
        let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(bytes).unwrap());
        let load = median_ms(
            || {
                Policy::new_trusted(bytes, arena.as_mut_slice(), &trusted).expect("loads");
            },
            runs,
        );
        println!(
            "| {} | {} | {:.1} ms | {:.2} | {:.1} ms | {:.1} ms |",
            std::path::Path::new(p)
                .file_name()
                .map_or(p.clone(), |n| n.to_string_lossy().into_owned()),
            bytes.len(),
            v,
            bytes.len() as f64 / v / 1e6,
            parse,
            load
        );
    }
}
