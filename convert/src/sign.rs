//! Signing blobs: Ed25519 key files (`wrist keygen`) and the signature section (`wrist sign`,
//! `wrist convert --sign`). The format of the section and of the signed message is
//! [`wrist_runtime::signature`]'s; the devices check it with `Policy::new_trusted`.
//!
//! Key files (fixed sizes, so a wrong file is refused by its length and magic):
//!
//! | file | bytes |
//! |---|---|
//! | secret key (`<name>.key`) | `b"WRISTSK1"`, the 32-byte Ed25519 seed (RFC 8032 secret key), the 32-byte public key: 72 bytes |
//! | public key (`<name>.pub`) | `b"WRISTPK1"`, the 32-byte public key: 40 bytes |
//!
//! The secret file is written with mode 0600. The public file is what a firmware embeds
//! (`include_bytes!` + [`wrist_runtime::signature::public_key_from_file`]).

use crate::aligned::AlignedBytes;
use ed25519_compact::{KeyPair, Seed};
use std::path::Path;
use thiserror::Error;
use wrist_runtime::blob::Blob;
use wrist_runtime::signature::{
    self, PublicKey, SignatureSection, HASH_ALG_SHA512, PUBLIC_KEY_FILE_LEN, PUBLIC_KEY_FILE_MAGIC,
    SIG_ALG_ED25519,
};

/// Magic of the secret-key file.
pub const SECRET_KEY_FILE_MAGIC: [u8; 8] = *b"WRISTSK1";
/// Length of the secret-key file.
pub const SECRET_KEY_FILE_LEN: usize = 72;

/// Why a key file or a signing request was refused.
#[derive(Debug, Error, PartialEq)]
pub enum KeyError {
    /// The file has another length than its kind of key file.
    #[error("{path}: a wrist {kind} key file is {expected} bytes, this one is {found}")]
    WrongSize {
        /// The file.
        path: String,
        /// "secret" or "public".
        kind: &'static str,
        /// Bytes expected.
        expected: usize,
        /// Bytes found.
        found: usize,
    },
    /// The file does not start with the key file's magic.
    #[error("{path}: not a wrist {kind} key file (expected it to start with {magic:?}){hint}")]
    BadMagic {
        /// The file.
        path: String,
        /// "secret" or "public".
        kind: &'static str,
        /// The expected magic.
        magic: &'static str,
        /// A hint when the other kind of key file was given.
        hint: &'static str,
    },
    /// The secret file's public key is not the one its seed gives (a damaged or edited file).
    #[error("{path}: the public key stored in the secret key file does not match its seed")]
    Inconsistent {
        /// The file.
        path: String,
    },
    /// The seed is all zeros (not a key).
    #[error("{path}: the secret key is all zeros")]
    ZeroSeed {
        /// The file.
        path: String,
    },
    /// The OS random source failed.
    #[error("no randomness for a new key: {0}")]
    Random(String),
    /// A file could not be read or written.
    #[error("{path}: {why}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        why: String,
    },
    /// A policy identity that is not 1 to 16 bytes without zero bytes.
    #[error("policy identity {0:?}: give a name of 1 to 16 bytes (no NUL)")]
    PolicyId(String),
    /// What was to be signed is not a valid blob.
    #[error("not a valid wrist blob, refusing to sign it: {0}")]
    NotABlob(wrist_runtime::Error),
}

/// An Ed25519 signing key.
#[derive(Clone)]
pub struct SigningKey {
    seed: [u8; 32],
    public: PublicKey,
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SigningKey({})", hex(&self.public))
    }
}

/// Lower-case hex of bytes.
pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn io_err(path: &Path, e: std::io::Error) -> KeyError {
    KeyError::Io {
        path: path.display().to_string(),
        why: e.to_string(),
    }
}

impl SigningKey {
    /// The key for a 32-byte seed (the RFC 8032 secret key); refuses the all-zero seed.
    pub fn from_seed(seed: [u8; 32], path: &str) -> Result<Self, KeyError> {
        let kp = KeyPair::try_from_seed(Seed::new(seed)).map_err(|_| KeyError::ZeroSeed {
            path: path.to_string(),
        })?;
        Ok(SigningKey {
            seed,
            public: *kp.pk,
        })
    }

    /// A new key from the operating system's random source.
    pub fn generate() -> Result<Self, KeyError> {
        let mut seed = [0u8; 32];
        getrandom::fill(&mut seed).map_err(|e| KeyError::Random(e.to_string()))?;
        Self::from_seed(seed, "<random>")
    }

    /// The public key.
    pub fn public(&self) -> PublicKey {
        self.public
    }

    /// The secret-key file's bytes.
    pub fn to_file_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(SECRET_KEY_FILE_LEN);
        v.extend_from_slice(&SECRET_KEY_FILE_MAGIC);
        v.extend_from_slice(&self.seed);
        v.extend_from_slice(&self.public);
        v
    }

    /// Decodes a secret-key file (`path` names it in errors).
    pub fn from_file_bytes(b: &[u8], path: &str) -> Result<Self, KeyError> {
        if b.len() != SECRET_KEY_FILE_LEN {
            return Err(KeyError::WrongSize {
                path: path.to_string(),
                kind: "secret",
                expected: SECRET_KEY_FILE_LEN,
                found: b.len(),
            });
        }
        if b[..8] != SECRET_KEY_FILE_MAGIC {
            return Err(KeyError::BadMagic {
                path: path.to_string(),
                kind: "secret",
                magic: "WRISTSK1",
                hint: if b[..8] == PUBLIC_KEY_FILE_MAGIC {
                    "; this is a public key file: sign with the .key file `wrist keygen` wrote"
                } else {
                    ""
                },
            });
        }
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&b[8..40]);
        let k = Self::from_seed(seed, path)?;
        if k.public[..] != b[40..72] {
            return Err(KeyError::Inconsistent {
                path: path.to_string(),
            });
        }
        Ok(k)
    }

    /// Reads a secret-key file.
    pub fn read(path: &Path) -> Result<Self, KeyError> {
        let b = std::fs::read(path).map_err(|e| io_err(path, e))?;
        Self::from_file_bytes(&b, &path.display().to_string())
    }

    /// The signature section for `signed` (a blob up to and including its CRC), carrying
    /// `meta`'s security counter and policy identity.
    pub fn sign_section(&self, signed: &[u8], meta: &SignMeta) -> SignatureSection {
        // `from_seed` checked the seed, so this cannot fail; Ed25519 signing is deterministic
        // (no noise), so the same key, blob and meta give the same bytes.
        let kp = KeyPair::from_seed(Seed::new(self.seed));
        let msg = signature::signed_message(signed, meta.security_counter, &meta.policy_id);
        SignatureSection {
            signature_alg: SIG_ALG_ED25519,
            hash_alg: HASH_ALG_SHA512,
            security_counter: meta.security_counter,
            policy_id: meta.policy_id,
            signer: self.public,
            signature: *kp.sk.sign(msg, None),
        }
    }
}

/// The public-key file's bytes.
pub fn public_key_file_bytes(k: &PublicKey) -> Vec<u8> {
    let mut v = Vec::with_capacity(PUBLIC_KEY_FILE_LEN);
    v.extend_from_slice(&PUBLIC_KEY_FILE_MAGIC);
    v.extend_from_slice(k);
    v
}

/// Decodes a public-key file (`path` names it in errors).
pub fn public_key_from_file_bytes(b: &[u8], path: &str) -> Result<PublicKey, KeyError> {
    if b.len() != PUBLIC_KEY_FILE_LEN {
        return Err(KeyError::WrongSize {
            path: path.to_string(),
            kind: "public",
            expected: PUBLIC_KEY_FILE_LEN,
            found: b.len(),
        });
    }
    signature::public_key_from_file(b).ok_or_else(|| KeyError::BadMagic {
        path: path.to_string(),
        kind: "public",
        magic: "WRISTPK1",
        hint: if b[..8] == SECRET_KEY_FILE_MAGIC {
            "; this is a secret key file: give the .pub file"
        } else {
            ""
        },
    })
}

/// Reads a public-key file.
pub fn read_public_key(path: &Path) -> Result<PublicKey, KeyError> {
    let b = std::fs::read(path).map_err(|e| io_err(path, e))?;
    public_key_from_file_bytes(&b, &path.display().to_string())
}

/// Writes `<prefix>.key` (mode 0600, refusing to overwrite) and `<prefix>.pub`.
pub fn write_key_pair(k: &SigningKey, prefix: &Path) -> Result<(String, String), KeyError> {
    let sec = prefix.with_extension("key");
    let public = prefix.with_extension("pub");
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    {
        use std::io::Write;
        let mut f = opts.open(&sec).map_err(|e| io_err(&sec, e))?;
        f.write_all(&k.to_file_bytes())
            .map_err(|e| io_err(&sec, e))?;
    }
    std::fs::write(&public, public_key_file_bytes(&k.public)).map_err(|e| io_err(&public, e))?;
    Ok((sec.display().to_string(), public.display().to_string()))
}

/// What a signature carries besides the blob: the anti-rollback security counter and the
/// policy identity (both signed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SignMeta {
    /// Security counter (a device refuses blobs below its stored minimum).
    pub security_counter: u32,
    /// Policy identity (all zero: none).
    pub policy_id: signature::PolicyId,
}

impl SignMeta {
    /// Counter and identity from the command line's values (`policy_id` a name of 1 to 16
    /// bytes, without zero bytes).
    pub fn new(security_counter: u32, policy_id: Option<&str>) -> Result<Self, KeyError> {
        let policy_id = match policy_id {
            None => [0; signature::POLICY_ID_LEN],
            Some(n) => signature::policy_id(n).ok_or_else(|| KeyError::PolicyId(n.to_string()))?,
        };
        Ok(SignMeta {
            security_counter,
            policy_id,
        })
    }
}

/// Signs a blob: checks that it is a valid blob ([`Blob::parse`]: CRC, header, tensor table),
/// drops a signature section it may already carry, and appends a new one with `meta`'s
/// counter and identity.
pub fn sign_blob(bytes: &[u8], key: &SigningKey, meta: &SignMeta) -> Result<Vec<u8>, KeyError> {
    let signed = signed_part(bytes)?;
    let mut out = Vec::with_capacity(signed.len() + signature::SIG_SECTION_LEN);
    out.extend_from_slice(&signed);
    out.extend_from_slice(&key.sign_section(&signed, meta).to_bytes());
    Ok(out)
}

/// The part of a valid blob a signature covers (up to and including the CRC), with any
/// signature section dropped; what is not a valid blob is refused.
fn signed_part(bytes: &[u8]) -> Result<Vec<u8>, KeyError> {
    // A blob with a first-layout (108-byte) signature section: drop it by the preamble's
    // lengths, then parse the rest.
    let fr_len = match wrist_runtime::blob::framing(bytes) {
        Err(wrist_runtime::Error::SignatureSection { .. }) if bytes.len() >= 32 => {
            let wo = u64::from_le_bytes(bytes[16..24].try_into().unwrap_or([0; 8]));
            let wl = u64::from_le_bytes(bytes[24..32].try_into().unwrap_or([0; 8]));
            wo.checked_add(wl)
                .and_then(|v| v.checked_add(4))
                .map(|n| n as usize)
        }
        _ => None,
    };
    let body = match fr_len {
        Some(n) if n <= bytes.len() => &bytes[..n],
        _ => bytes,
    };
    let a = AlignedBytes::from_slice(body);
    let parsed = Blob::parse(a.as_slice()).map_err(KeyError::NotABlob)?;
    Ok(a.as_slice()[..parsed.total_len()].to_vec())
}

/// A Rust snippet that embeds `k` as a trusted key in a firmware.
pub fn rust_const(k: &PublicKey) -> String {
    let bytes: Vec<String> = k.iter().map(|b| format!("0x{b:02x}")).collect();
    let mut s = String::from("pub const TRUSTED_KEYS: [[u8; 32]; 1] = [[\n");
    for row in bytes.chunks(8) {
        s += &format!("    {},\n", row.join(", "));
    }
    s += "]];\n";
    s
}

/// A device's trust as the CLI's `--trust`, `--revoked`, `--min-counter` and `--policy-id` give
/// it: the key files read, the policy identity encoded.
pub struct TrustFiles {
    /// The trusted public keys.
    pub keys: Vec<PublicKey>,
    /// The revoked public keys.
    pub revoked: Vec<PublicKey>,
    /// The minimum security counter.
    pub min_counter: u32,
    /// The policy identity the signature must carry.
    pub policy_id: Option<wrist_runtime::signature::PolicyId>,
}

impl TrustFiles {
    /// Reads the key files; `policy_id` must be 1 to 16 bytes without NUL.
    pub fn read(
        trust: &[std::path::PathBuf],
        revoked: &[std::path::PathBuf],
        min_counter: u32,
        policy_id: Option<&str>,
    ) -> anyhow::Result<Self> {
        let read = |ps: &[std::path::PathBuf]| {
            ps.iter()
                .map(|p| read_public_key(p))
                .collect::<Result<Vec<_>, _>>()
        };
        let policy_id = match policy_id {
            None => None,
            Some(n) => Some(
                wrist_runtime::signature::policy_id(n)
                    .ok_or_else(|| anyhow::anyhow!("--policy-id {n:?}: 1 to 16 bytes, no NUL"))?,
            ),
        };
        Ok(TrustFiles {
            keys: read(trust)?,
            revoked: read(revoked)?,
            min_counter,
            policy_id,
        })
    }

    /// The runtime's [`Trust`](wrist_runtime::blob::Trust) over these keys.
    pub fn trust(&self) -> wrist_runtime::blob::Trust<'_> {
        wrist_runtime::blob::Trust {
            keys: &self.keys,
            revoked: &self.revoked,
            min_counter: self.min_counter,
            policy_id: self.policy_id,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_files_roundtrip_and_refuse_wrong_files() {
        let k = SigningKey::from_seed([3; 32], "t").unwrap();
        let f = k.to_file_bytes();
        assert_eq!(f.len(), SECRET_KEY_FILE_LEN);
        let k2 = SigningKey::from_file_bytes(&f, "t").unwrap();
        assert_eq!(k2.public(), k.public());
        let p = public_key_file_bytes(&k.public());
        assert_eq!(public_key_from_file_bytes(&p, "p"), Ok(k.public()));
        for n in [0, 1, 39, 41, 71, 73, 200] {
            let mut v = f.clone();
            v.resize(n, 7);
            assert!(matches!(
                SigningKey::from_file_bytes(&v, "t"),
                Err(KeyError::WrongSize { found, .. }) if found == n
            ));
            assert!(matches!(
                public_key_from_file_bytes(&v[..n.min(v.len())], "p"),
                Err(KeyError::WrongSize { .. })
            ));
        }
        // The public file where the secret is wanted (and a 72-byte file with its magic).
        let mut wrong = p.clone();
        wrong.resize(72, 0);
        assert!(matches!(
            SigningKey::from_file_bytes(&wrong, "t"),
            Err(KeyError::BadMagic { hint, .. }) if hint.contains("public key file")
        ));
        let mut edited = f.clone();
        edited[70] ^= 1;
        assert!(matches!(
            SigningKey::from_file_bytes(&edited, "t"),
            Err(KeyError::Inconsistent { .. })
        ));
        let mut zero = f.clone();
        zero[8..40].fill(0);
        assert!(matches!(
            SigningKey::from_file_bytes(&zero, "t"),
            Err(KeyError::ZeroSeed { .. })
        ));
        let g1 = SigningKey::generate().unwrap();
        let g2 = SigningKey::generate().unwrap();
        assert_ne!(g1.public(), g2.public());
    }

    #[test]
    fn refuses_to_sign_garbage() {
        let k = SigningKey::from_seed([3; 32], "t").unwrap();
        assert!(matches!(
            sign_blob(b"not a blob at all, just bytes", &k, &SignMeta::default()),
            Err(KeyError::NotABlob(_))
        ));
    }
}
