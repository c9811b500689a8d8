//! Shared pieces of the fuzz targets: a real (tiny, untrained) blob built once per process.

use std::sync::OnceLock;
use wrist_convert::{convert_dir, wgen, ConvertOptions};
use wrist_runtime::blob::{PREAMBLE_LEN, WEIGHT_ALIGN};

/// A real blob: the Push-T config with down_dims (8, 16), 4 DDIM steps, generator weights.
pub fn real_blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("wrist-fuzz-{}", std::process::id()));
        wgen::synth_pusht_checkpoint(&dir, &[8, 16], 3).expect("synthesise");
        let c = convert_dir(
            &dir,
            &ConvertOptions {
                ddim_steps: Some(4),
                ..Default::default()
            },
        )
        .expect("convert");
        let _ = std::fs::remove_dir_all(&dir);
        c.blob
    })
}

/// The header bytes (postcard header + tensor table) of a blob.
pub fn header_of(blob: &[u8]) -> &[u8] {
    let hl = u32::from_le_bytes(blob[12..16].try_into().unwrap()) as usize;
    &blob[PREAMBLE_LEN..PREAMBLE_LEN + hl]
}

/// The weight section of a blob.
pub fn weights_of(blob: &[u8]) -> &[u8] {
    let off = u64::from_le_bytes(blob[16..24].try_into().unwrap()) as usize;
    let len = u64::from_le_bytes(blob[24..32].try_into().unwrap()) as usize;
    &blob[off..off + len]
}

/// A complete blob around `header` and `weights`, with a correct CRC, in 64-byte-aligned memory
/// (u64 words; the runtime needs 4).
pub fn assemble(header: &[u8], weights: &[u8], out: &mut Vec<u64>) -> usize {
    let woff = (PREAMBLE_LEN + header.len()).div_ceil(WEIGHT_ALIGN) * WEIGHT_ALIGN;
    let total = woff + weights.len() + 4;
    out.clear();
    out.resize(total.div_ceil(8), 0);
    let bytes = as_bytes_mut(out);
    bytes[..8].copy_from_slice(&wrist_runtime::blob::MAGIC);
    bytes[8..12].copy_from_slice(&wrist_runtime::blob::FORMAT_VERSION.to_le_bytes());
    bytes[12..16].copy_from_slice(&(header.len() as u32).to_le_bytes());
    bytes[16..24].copy_from_slice(&(woff as u64).to_le_bytes());
    bytes[24..32].copy_from_slice(&(weights.len() as u64).to_le_bytes());
    bytes[PREAMBLE_LEN..PREAMBLE_LEN + header.len()].copy_from_slice(header);
    bytes[woff..woff + weights.len()].copy_from_slice(weights);
    let crc = wrist_runtime::crc::crc32(&bytes[..total - 4]);
    bytes[total - 4..total].copy_from_slice(&crc.to_le_bytes());
    total
}

/// Views u64 words as bytes.
pub fn as_bytes_mut(v: &mut [u64]) -> &mut [u8] {
    let n = v.len() * 8;
    // SAFETY: u64 has no padding and every byte pattern is a valid u8; the length covers exactly
    // the words' bytes and the unique borrow is carried over.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut u8, n) }
}

/// The key the `signed_blob` target trusts (a fixed test seed).
pub fn fuzz_key() -> &'static wrist_convert::sign::SigningKey {
    static K: OnceLock<wrist_convert::sign::SigningKey> = OnceLock::new();
    K.get_or_init(|| {
        wrist_convert::sign::SigningKey::from_seed([0x42; 32], "fuzz key").expect("non-zero")
    })
}

/// A small blob, signed by [`fuzz_key`]: the real blob's header around a 256-byte weight
/// section (framing, CRC and signature are valid; the tensor table points past the section, so
/// `Blob::parse` refuses it after the signature checks, which is what keeps each run fast).
pub fn small_signed_blob() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| {
        let mut words = Vec::new();
        let n = assemble(header_of(real_blob()), &[7u8; 256], &mut words);
        let unsigned = as_bytes_mut(&mut words)[..n].to_vec();
        let signed = wrist_runtime::blob::signed_part(&unsigned)
            .expect("framing")
            .to_vec();
        let mut out = signed.clone();
        out.extend_from_slice(
            &fuzz_key()
                .sign_section(&signed, &wrist_convert::sign::SignMeta::default())
                .to_bytes(),
        );
        out
    })
}

/// A copy of `bytes` in leaked 8-byte-aligned memory (blobs must be 4-byte aligned), for
/// targets that keep a policy across runs.
pub fn leaked_copy(bytes: &[u8]) -> &'static [u8] {
    let out = leaked_zeroed(bytes.len());
    out.copy_from_slice(bytes);
    out
}

/// `n` zeroed bytes of leaked 8-byte-aligned memory (an arena).
pub fn leaked_zeroed(n: usize) -> &'static mut [u8] {
    let words: &'static mut [u64] = vec![0u64; n.div_ceil(8)].leak();
    &mut as_bytes_mut(words)[..n]
}
