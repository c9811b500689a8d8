//! Signature checks on fuzzed blobs: a small signed blob with a fuzzed signature section (any
//! length), or with fuzzed byte edits anywhere; and the key-file parsers on the raw input. `verify_trusted` and `Blob::parse` must return,
//! never panic, and only the unchanged signed bytes with the unchanged signature may verify
//! (Ed25519 as used here is not malleable).
#![no_main]
use libfuzzer_sys::fuzz_target;
use wrist_runtime::blob::{framing, verify_trusted, Blob, Trust};

fuzz_target!(|data: &[u8]| {
    let good = wrist_fuzz::small_signed_blob();
    let signed_len = framing(good).expect("valid").signed_len;
    let key = wrist_fuzz::fuzz_key().public();
    // Key files of any size and content: typed errors, never a panic.
    let _ = wrist_convert::sign::SigningKey::from_file_bytes(data, "fuzz");
    let _ = wrist_convert::sign::public_key_from_file_bytes(data, "fuzz");
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let cand: Vec<u8> = if mode & 1 == 0 {
        // the signed part, then the fuzzed bytes as the section
        let mut v = good[..signed_len].to_vec();
        v.extend_from_slice(rest);
        v
    } else {
        // (offset u16, value) edits anywhere, then an optional cut
        let mut v = good.to_vec();
        for e in rest.chunks_exact(3) {
            let at = u16::from_le_bytes([e[0], e[1]]) as usize % v.len();
            v[at] = e[2];
        }
        if mode & 2 != 0 && !rest.is_empty() {
            let cut = rest[0] as usize % v.len();
            v.truncate(v.len() - cut);
        }
        v
    };
    if let Ok(k) = verify_trusted(&cand, &Trust::keys(&[key])) {
        assert_eq!(k.signer, key);
        assert_eq!(cand.len(), good.len(), "only the original verifies");
        assert_eq!(&cand[..], good, "only the original verifies");
    }
    // Vec<u8> from the system allocator is at least 8-byte aligned; Blob::parse checks anyway.
    let _ = Blob::parse(&cand);
});
