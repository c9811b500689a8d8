//! Signed blobs: the optional signature section after the CRC, and its verification.
//!
//! ```text
//! offset  size  field (the section starts right after the blob's CRC-32)
//! 0       8     magic b"WRISTSG2"
//! 8       1     signature algorithm (1 = Ed25519, RFC 8032)
//! 9       1     hash algorithm (1 = SHA-512)
//! 10      2     reserved, zero
//! 12      4     security counter, u32 LE (anti-rollback: a device refuses a blob whose counter
//!               is below the minimum it stores)
//! 16      16    policy identity (a name of at most 16 bytes, zero-padded; all zero: none)
//! 32      32    the signer's Ed25519 public key
//! 64      64    the Ed25519 signature
//! ```
//! The signature is over the message
//! `DOMAIN || sig_alg || hash_alg || counter (4 bytes LE) || policy identity (16) || SHA-512(blob[..s])`,
//! where `s` is the offset of the section: every byte of the blob (preamble, header, weights,
//! CRC) and the counter and identity go through the signature, so neither can be changed
//! without the signer's key. Hashing reads the blob in place, block by block, so verifying needs
//! no memory beyond the hash state (a few hundred bytes of stack), whatever the blob's size.
//!
//! The first section layout (magic `b"WRISTSIG"`, 108 bytes, no counter) is refused with
//! [`Error::SignatureSection`]: such a blob carries no counter a device could check, so it must be
//! signed again (`wrist sign`).
//!
//! The cryptography is `ed25519-compact` (no_std, no heap, default features off): its Ed25519
//! verification and its SHA-512. Nothing here implements either.
#![forbid(unsafe_code)]

use crate::error::Error;

/// First 8 bytes of the signature section.
pub const SIG_MAGIC: [u8; 8] = *b"WRISTSG2";
/// Magic of the first section layout (no security counter), refused.
pub const SIG_MAGIC_V1: [u8; 8] = *b"WRISTSIG";
/// Length of the signature section.
pub const SIG_SECTION_LEN: usize = 128;
/// Signature algorithm id of Ed25519.
pub const SIG_ALG_ED25519: u8 = 1;
/// Hash algorithm id of SHA-512.
pub const HASH_ALG_SHA512: u8 = 1;
/// Domain separation prefix of the signed message (so a blob signature cannot be replayed as a
/// signature over anything else the same key signs).
pub const DOMAIN: [u8; 24] = *b"wrist-blob-signature-v2\0";
/// Length of the signed message.
pub const MESSAGE_LEN: usize = DOMAIN.len() + 2 + 4 + POLICY_ID_LEN + 64;
/// Bytes of a policy identity.
pub const POLICY_ID_LEN: usize = 16;

/// An Ed25519 public key (the 32 bytes of RFC 8032).
pub type PublicKey = [u8; 32];

/// A policy identity: a name of at most [`POLICY_ID_LEN`] bytes, zero-padded (all zero: none).
pub type PolicyId = [u8; POLICY_ID_LEN];

/// The identity for a name; `None` when it is empty, longer than 16 bytes or holds a zero byte.
pub fn policy_id(name: &str) -> Option<PolicyId> {
    let b = name.as_bytes();
    if b.is_empty() || b.len() > POLICY_ID_LEN || b.contains(&0) {
        return None;
    }
    let mut id = [0u8; POLICY_ID_LEN];
    id[..b.len()].copy_from_slice(b);
    Some(id)
}

/// The name an identity holds (up to its first zero byte); `None` when it is not UTF-8.
pub fn policy_id_str(id: &PolicyId) -> Option<&str> {
    let n = id.iter().position(|&b| b == 0).unwrap_or(POLICY_ID_LEN);
    core::str::from_utf8(&id[..n]).ok()
}

/// A decoded signature section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SignatureSection {
    /// Signature algorithm id ([`SIG_ALG_ED25519`]).
    pub signature_alg: u8,
    /// Hash algorithm id ([`HASH_ALG_SHA512`]).
    pub hash_alg: u8,
    /// The anti-rollback security counter (signed).
    pub security_counter: u32,
    /// The policy identity (signed; all zero when the signer gave none).
    pub policy_id: PolicyId,
    /// The signer's public key.
    pub signer: PublicKey,
    /// The signature.
    pub signature: [u8; 64],
}

impl SignatureSection {
    /// Decodes a section (exactly [`SIG_SECTION_LEN`] bytes). Checks the framing and the
    /// algorithm ids; the signature itself is checked by [`verify`].
    pub fn parse(b: &[u8]) -> Result<Self, Error> {
        if b.len() >= 8 && b[..8] == SIG_MAGIC_V1 {
            return Err(Error::SignatureSection {
                reason: "a first-layout signature (no security counter): sign the blob again with `wrist sign`",
            });
        }
        if b.len() != SIG_SECTION_LEN {
            return Err(Error::SignatureSection {
                reason: "the bytes after the checksum are not one 128-byte signature section",
            });
        }
        if b[..8] != SIG_MAGIC {
            return Err(Error::SignatureSection {
                reason: "bad magic (expected \"WRISTSG2\")",
            });
        }
        let (signature_alg, hash_alg) = (b[8], b[9]);
        if signature_alg != SIG_ALG_ED25519 || hash_alg != HASH_ALG_SHA512 {
            return Err(Error::UnsupportedSignature {
                signature_alg,
                hash_alg,
            });
        }
        if b[10] != 0 || b[11] != 0 {
            return Err(Error::SignatureSection {
                reason: "reserved bytes are not zero",
            });
        }
        let security_counter = u32::from_le_bytes([b[12], b[13], b[14], b[15]]);
        let mut policy_id = [0u8; POLICY_ID_LEN];
        policy_id.copy_from_slice(&b[16..32]);
        let mut signer = [0u8; 32];
        signer.copy_from_slice(&b[32..64]);
        let mut signature = [0u8; 64];
        signature.copy_from_slice(&b[64..128]);
        Ok(SignatureSection {
            signature_alg,
            hash_alg,
            security_counter,
            policy_id,
            signer,
            signature,
        })
    }

    /// The section's bytes.
    pub fn to_bytes(&self) -> [u8; SIG_SECTION_LEN] {
        let mut b = [0u8; SIG_SECTION_LEN];
        b[..8].copy_from_slice(&SIG_MAGIC);
        b[8] = self.signature_alg;
        b[9] = self.hash_alg;
        b[12..16].copy_from_slice(&self.security_counter.to_le_bytes());
        b[16..32].copy_from_slice(&self.policy_id);
        b[32..64].copy_from_slice(&self.signer);
        b[64..].copy_from_slice(&self.signature);
        b
    }
}

/// A short id for a key, for messages and logs: its first 8 bytes, big-endian (the first 16 hex
/// digits of the key as `wrist keygen` prints it).
pub fn key_id(k: &PublicKey) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&k[..8]);
    u64::from_be_bytes(a)
}

/// The message an Ed25519 signature over `signed` (the blob up to its signature section) with
/// this security counter and policy identity covers.
pub fn signed_message(signed: &[u8], security_counter: u32, id: &PolicyId) -> [u8; MESSAGE_LEN] {
    let mut h = ed25519_compact::sha512::Hash::new();
    h.update(signed);
    let digest = h.finalize();
    let mut m = [0u8; MESSAGE_LEN];
    let d = DOMAIN.len();
    m[..d].copy_from_slice(&DOMAIN);
    m[d] = SIG_ALG_ED25519;
    m[d + 1] = HASH_ALG_SHA512;
    m[d + 2..d + 6].copy_from_slice(&security_counter.to_le_bytes());
    m[d + 6..d + 6 + POLICY_ID_LEN].copy_from_slice(id);
    m[d + 6 + POLICY_ID_LEN..].copy_from_slice(&digest);
    m
}

/// Checks `section`'s signature over `signed` with the section's own key
/// (`Error::BadSignature` when any byte of `signed` or of the signature differs from what was
/// signed). Whether that key is trusted is the caller's question: see
/// [`crate::blob::verify_trusted`].
pub fn verify(signed: &[u8], section: &SignatureSection) -> Result<(), Error> {
    let pk = ed25519_compact::PublicKey::new(section.signer);
    let sig = ed25519_compact::Signature::new(section.signature);
    pk.verify(
        signed_message(signed, section.security_counter, &section.policy_id),
        &sig,
    )
    .map_err(|_| Error::BadSignature)
}

/// Decodes the public-key file `wrist keygen` writes (`b"WRISTPK1"` then the 32 key bytes),
/// e.g. from `include_bytes!` in a `const` (a malformed file then fails the build).
pub const fn public_key_from_file(b: &[u8]) -> Option<PublicKey> {
    if b.len() != PUBLIC_KEY_FILE_LEN {
        return None;
    }
    let mut i = 0;
    while i < 8 {
        if b[i] != PUBLIC_KEY_FILE_MAGIC[i] {
            return None;
        }
        i += 1;
    }
    let mut k = [0u8; 32];
    let mut j = 0;
    while j < 32 {
        k[j] = b[8 + j];
        j += 1;
    }
    Some(k)
}

/// Magic of the public-key file.
pub const PUBLIC_KEY_FILE_MAGIC: [u8; 8] = *b"WRISTPK1";
/// Length of the public-key file.
pub const PUBLIC_KEY_FILE_LEN: usize = 40;

#[cfg(test)]
mod tests {
    use super::*;

    fn keypair(seed: u8) -> ed25519_compact::KeyPair {
        ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new([seed; 32]))
    }

    fn sign(data: &[u8], seed: u8) -> SignatureSection {
        let kp = keypair(seed);
        SignatureSection {
            signature_alg: SIG_ALG_ED25519,
            hash_alg: HASH_ALG_SHA512,
            security_counter: 7,
            policy_id: policy_id("pusht").unwrap(),
            signer: *kp.pk,
            signature: *kp
                .sk
                .sign(signed_message(data, 7, &policy_id("pusht").unwrap()), None),
        }
    }

    #[test]
    fn roundtrip_and_every_altered_bit_is_refused() {
        let data: std::vec::Vec<u8> = (0..300u32).map(|i| (i * 7 + 3) as u8).collect();
        let s = sign(&data, 5);
        assert_eq!(SignatureSection::parse(&s.to_bytes()), Ok(s));
        assert_eq!(verify(&data, &s), Ok(()));
        for i in 0..data.len() {
            let mut d = data.clone();
            d[i] ^= 1 << (i % 8);
            assert_eq!(verify(&d, &s), Err(Error::BadSignature), "byte {i}");
        }
        for i in 0..64 {
            let mut t = s;
            t.signature[i] ^= 0x10;
            assert_eq!(verify(&data, &t), Err(Error::BadSignature), "sig byte {i}");
        }
        // The counter and the identity are signed: neither can be changed.
        let mut older = s;
        older.security_counter = 6;
        assert_eq!(verify(&data, &older), Err(Error::BadSignature));
        let mut renamed = s;
        renamed.policy_id = policy_id("pushT").unwrap();
        assert_eq!(verify(&data, &renamed), Err(Error::BadSignature));
        // A valid signature under another key does not verify as this key's.
        let mut other = sign(&data, 6);
        other.signer = s.signer;
        assert_eq!(verify(&data, &other), Err(Error::BadSignature));
        // Shorter and longer data (the hash covers the length).
        assert_eq!(
            verify(&data[..data.len() - 1], &s),
            Err(Error::BadSignature)
        );
    }

    #[test]
    fn section_framing_errors() {
        let b = sign(b"x", 1).to_bytes();
        for n in [0, 1, 107, 108, 127, 129, 300] {
            let mut v = std::vec::Vec::from(&b[..]);
            v.resize(n, 0);
            assert!(matches!(
                SignatureSection::parse(&v),
                Err(Error::SignatureSection { .. })
            ));
        }
        let mut m = b;
        m[0] = b'X';
        assert!(matches!(
            SignatureSection::parse(&m),
            Err(Error::SignatureSection { .. })
        ));
        let mut h = b;
        h[9] = 2; // e.g. SHA-256
        assert_eq!(
            SignatureSection::parse(&h),
            Err(Error::UnsupportedSignature {
                signature_alg: 1,
                hash_alg: 2
            })
        );
        let mut v1 = std::vec::Vec::from(&b[..108]);
        v1[..8].copy_from_slice(&SIG_MAGIC_V1);
        assert!(matches!(
            SignatureSection::parse(&v1),
            Err(Error::SignatureSection { reason }) if reason.contains("sign the blob again")
        ));
        let mut r = b;
        r[11] = 1;
        assert!(matches!(
            SignatureSection::parse(&r),
            Err(Error::SignatureSection { .. })
        ));
    }

    #[test]
    fn public_key_file() {
        let mut f = [0u8; PUBLIC_KEY_FILE_LEN];
        f[..8].copy_from_slice(&PUBLIC_KEY_FILE_MAGIC);
        f[8..].copy_from_slice(&[7u8; 32]);
        assert_eq!(public_key_from_file(&f), Some([7u8; 32]));
        assert_eq!(public_key_from_file(&f[..39]), None);
        f[0] = 0;
        assert_eq!(public_key_from_file(&f), None);
        assert_eq!(key_id(&[0xab; 32]), 0xabab_abab_abab_abab);
        let id = policy_id("pusht-state").unwrap();
        assert_eq!(policy_id_str(&id), Some("pusht-state"));
        assert_eq!(
            policy_id_str(&policy_id("0123456789abcdef").unwrap()),
            Some("0123456789abcdef")
        );
        assert_eq!(policy_id(""), None);
        assert_eq!(policy_id("0123456789abcdefg"), None);
        assert_eq!(policy_id("a\0b"), None);
    }

    #[test]
    fn matches_rfc8032_test_vector_1() {
        // RFC 8032 §7.1 TEST 1: the empty message, checked through the same crate call.
        let sk = [
            0x9d, 0x61, 0xb1, 0x9d, 0xef, 0xfd, 0x5a, 0x60, 0xba, 0x84, 0x4a, 0xf4, 0x92, 0xec,
            0x2c, 0xc4, 0x44, 0x49, 0xc5, 0x69, 0x7b, 0x32, 0x69, 0x19, 0x70, 0x3b, 0xac, 0x03,
            0x1c, 0xae, 0x7f, 0x60,
        ];
        let kp = ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new(sk));
        let pk_expected = [
            0xd7, 0x5a, 0x98, 0x01, 0x82, 0xb1, 0x0a, 0xb7, 0xd5, 0x4b, 0xfe, 0xd3, 0xc9, 0x64,
            0x07, 0x3a, 0x0e, 0xe1, 0x72, 0xf3, 0xda, 0xa6, 0x23, 0x25, 0xaf, 0x02, 0x1a, 0x68,
            0xf7, 0x07, 0x51, 0x1a,
        ];
        assert_eq!(*kp.pk, pk_expected);
        let sig = kp.sk.sign(b"", None);
        assert_eq!(&sig[..8], &[0xe5, 0x56, 0x43, 0x00, 0xc3, 0x60, 0xac, 0x72]);
    }
}
