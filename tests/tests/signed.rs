//! Signed blobs: `Policy::new_trusted` loads a blob signed by a trusted key and refuses an
//! unsigned blob, a blob signed by another key, any altered byte and any malformed signature
//! section, each with its own typed error, without touching the arena; the untrusted loader
//! (`Policy::new`) keeps taking signed and unsigned blobs.

use std::sync::OnceLock;
use wrist_convert::sign::{SignMeta, SigningKey};
use wrist_convert::AlignedBytes;
use wrist_runtime::blob::{framing, verify_trusted, Blob, Trust};
use wrist_runtime::signature::{key_id, policy_id, SIG_SECTION_LEN};
use wrist_runtime::{Error, Observation, Policy};
use wrist_tests::{fix_crc, other_signing_key, test_signing_key, tiny_checkpoint};

fn unsigned() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| tiny_checkpoint().expect("tiny checkpoint converts").1)
}

/// The security counter of the test's signed blob.
const COUNTER: u32 = 3;

/// Signs with counter [`COUNTER`] and policy identity "tiny".
fn sign_blob(bytes: &[u8], key: &SigningKey) -> Result<Vec<u8>, wrist_convert::sign::KeyError> {
    sign_with(bytes, key, COUNTER, Some("tiny"))
}

fn sign_with(
    bytes: &[u8],
    key: &SigningKey,
    counter: u32,
    id: Option<&str>,
) -> Result<Vec<u8>, wrist_convert::sign::KeyError> {
    wrist_convert::sign::sign_blob(bytes, key, &SignMeta::new(counter, id)?)
}

fn signed() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| sign_blob(unsigned(), &test_signing_key()).expect("signs"))
}

fn trusted() -> [[u8; 32]; 1] {
    [test_signing_key().public()]
}

/// Loads with `new_trusted` into an arena filled with 0xA5; on error, checks the arena is as it
/// was.
fn load_trusted(bytes: &[u8], keys: &[[u8; 32]]) -> Result<(), Error> {
    load_with(bytes, &Trust::keys(keys))
}

/// [`load_trusted`] with a whole trust policy.
fn load_with(bytes: &[u8], trust: &Trust<'_>) -> Result<(), Error> {
    let a = AlignedBytes::from_slice(bytes);
    let mut arena = AlignedBytes::zeroed(64 << 20);
    arena.as_mut_slice().fill(0xA5);
    let r = Policy::new_trusted(a.as_slice(), arena.as_mut_slice(), trust).map(|_| ());
    if r.is_err() {
        assert!(
            arena.as_slice().iter().all(|&b| b == 0xA5),
            "a refused blob must not touch the arena"
        );
    }
    r
}

fn signed_len() -> usize {
    signed().len() - SIG_SECTION_LEN
}

#[test]
fn signed_blob_loads_and_runs_like_the_unsigned_one() {
    assert_eq!(signed().len(), unsigned().len() + SIG_SECTION_LEN);
    assert_eq!(&signed()[..unsigned().len()], unsigned());
    load_trusted(signed(), &trusted()).expect("trusted signer loads");
    // Among several trusted keys.
    let keys = [other_signing_key().public(), test_signing_key().public()];
    load_trusted(signed(), &keys).expect("one of several trusted keys");
    // Signing is deterministic: the same key and blob give the same bytes.
    assert_eq!(
        sign_blob(unsigned(), &test_signing_key()).unwrap(),
        signed()
    );
    // Re-signing replaces the section rather than stacking another.
    let re = sign_blob(signed(), &other_signing_key()).unwrap();
    assert_eq!(re.len(), signed().len());
    assert_eq!(
        verify_trusted(&re, &Trust::keys(&[other_signing_key().public()])).map(|s| s.signer),
        Ok(other_signing_key().public())
    );

    // Same actions from the signed and the unsigned blob (the section changes no weight).
    let run = |bytes: &[u8], trusted_load: bool| -> Vec<u32> {
        let a = AlignedBytes::from_slice(bytes);
        let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
        let mut p = if trusted_load {
            Policy::new_trusted(a.as_slice(), arena.as_mut_slice(), &Trust::keys(&trusted()))
                .unwrap()
        } else {
            Policy::new(a.as_slice(), arena.as_mut_slice()).unwrap()
        };
        let cfg = p.config().clone();
        let frame = vec![117u8; cfg.image.frame_bytes()];
        let state = vec![200.0f32; cfg.state_dim as usize];
        let mut act = vec![0.0f32; cfg.action_dim as usize];
        p.set_seed(7);
        let mut out = Vec::new();
        for _ in 0..cfg.n_action_steps + 1 {
            p.select_action(
                &Observation {
                    images: &[&frame],
                    state: &state,
                    env_state: &[],
                },
                None,
                &mut act,
            )
            .unwrap();
            out.extend(act.iter().map(|v| v.to_bits()));
        }
        out
    };
    let reference = run(unsigned(), false);
    assert_eq!(run(signed(), true), reference);
    assert_eq!(
        run(signed(), false),
        reference,
        "Policy::new takes signed blobs"
    );
}

#[test]
fn older_revoked_and_other_policy_blobs_are_refused() {
    let keys = trusted();
    let t = Trust::keys(&keys);
    // The counter: equal and higher load, lower is refused, on every counter boundary.
    for min in [0, 1, COUNTER - 1, COUNTER] {
        load_with(signed(), &t.min_counter(min)).expect("counter at or above the minimum");
    }
    for min in [COUNTER + 1, COUNTER + 100, u32::MAX] {
        assert_eq!(
            load_with(signed(), &t.min_counter(min)),
            Err(Error::Rollback {
                counter: COUNTER,
                minimum: min
            })
        );
    }
    // A newer release signed with a higher counter loads where the old one is refused.
    let newer = sign_with(unsigned(), &test_signing_key(), COUNTER + 1, Some("tiny")).unwrap();
    load_with(&newer, &t.min_counter(COUNTER + 1)).expect("newer release");
    // The counter cannot be raised without the key: editing it breaks the signature.
    let mut forged = signed().to_vec();
    let c = signed_len() + 12;
    forged[c..c + 4].copy_from_slice(&(COUNTER + 1).to_le_bytes());
    assert_eq!(
        load_with(&forged, &t.min_counter(COUNTER + 1)),
        Err(Error::BadSignature)
    );
    // Revocation: a revoked key is refused even while it is listed as trusted; other trusted
    // keys still load.
    let both = [test_signing_key().public(), other_signing_key().public()];
    let revoked = [test_signing_key().public()];
    let tr = Trust::keys(&both).revoked(&revoked);
    assert_eq!(
        load_with(signed(), &tr),
        Err(Error::RevokedSigner {
            key_id: key_id(&test_signing_key().public())
        })
    );
    let by_other = sign_blob(unsigned(), &other_signing_key()).unwrap();
    load_with(&by_other, &tr).expect("the other key is not revoked");
    // The policy identity: the device's own loads; another, or none, is refused.
    load_with(signed(), &t.policy(policy_id("tiny").unwrap())).expect("same policy");
    assert_eq!(
        load_with(signed(), &t.policy(policy_id("pusht").unwrap())),
        Err(Error::WrongPolicy)
    );
    let anonymous = sign_with(unsigned(), &test_signing_key(), COUNTER, None).unwrap();
    assert_eq!(
        load_with(&anonymous, &t.policy(policy_id("tiny").unwrap())),
        Err(Error::WrongPolicy)
    );
    load_with(&anonymous, &t).expect("no identity required");
    // verify_trusted returns the signed counter and identity.
    let sec = verify_trusted(signed(), &t).unwrap();
    assert_eq!(sec.security_counter, COUNTER);
    assert_eq!(sec.policy_id, policy_id("tiny").unwrap());
    // The first section layout (no counter) is refused, with a message that says what to do;
    // `wrist sign` replaces it.
    let mut v1 = unsigned().to_vec();
    v1.extend_from_slice(b"WRISTSIG");
    v1.extend_from_slice(&[1, 1, 0, 0]);
    v1.extend_from_slice(&[0u8; 96]);
    assert!(matches!(
        load_with(&v1, &t),
        Err(Error::SignatureSection { reason }) if reason.contains("sign the blob again")
    ));
    assert_eq!(sign_blob(&v1, &test_signing_key()).unwrap(), signed());
}

#[test]
fn unsigned_and_untrusted_are_refused() {
    assert_eq!(load_trusted(unsigned(), &trusted()), Err(Error::Unsigned));
    let other = sign_blob(unsigned(), &other_signing_key()).unwrap();
    assert_eq!(
        load_trusted(&other, &trusted()),
        Err(Error::UntrustedSigner {
            key_id: key_id(&other_signing_key().public())
        })
    );
    // No trusted keys at all: nothing signed loads.
    assert!(matches!(
        load_trusted(signed(), &[]),
        Err(Error::UntrustedSigner { .. })
    ));
    // The untrusted loader still takes the unsigned blob.
    let a = AlignedBytes::from_slice(unsigned());
    let mut arena = AlignedBytes::zeroed(Policy::arena_bytes(a.as_slice()).unwrap());
    Policy::new(a.as_slice(), arena.as_mut_slice()).expect("unsigned blobs load where allowed");
}

/// Offsets spread over every part of the blob: preamble, header, tensor table, padding,
/// weights, CRC, the signature section's key and signature.
fn probe_offsets() -> Vec<usize> {
    let b = signed();
    let fr = framing(b).unwrap();
    let mut v = vec![
        12,
        16,
        24,
        31,
        32,
        40,
        fr.header_end - 1,
        fr.weights_offset - 1,
    ];
    let w = fr.weights_end - fr.weights_offset;
    for k in 0..40 {
        v.push(fr.weights_offset + k * (w / 40));
    }
    v.extend([fr.weights_end - 1, fr.signed_len - 4, fr.signed_len - 1]);
    v
}

#[test]
fn every_altered_byte_is_refused() {
    let s = signed_len();
    for off in probe_offsets() {
        // A plain flip: the CRC or the signature catches it; with the CRC fixed up (what a
        // tamperer does), only the signature does.
        let mut b = signed().to_vec();
        b[off] ^= 0x01;
        let plain = load_trusted(&b, &trusted());
        assert!(plain.is_err(), "byte {off}: altered blob loaded");
        if off < s - 4 {
            let (body, _) = b.split_at_mut(s);
            fix_crc(body);
            let r = load_trusted(&b, &trusted());
            assert!(
                matches!(
                    r,
                    Err(Error::BadSignature
                        | Error::InvalidField { .. }
                        | Error::Truncated { .. }
                        | Error::SignatureSection { .. }
                        | Error::UnsupportedVersion { .. })
                ),
                "byte {off} with CRC fixed: {r:?}"
            );
            // Past the preamble's framing fields, it is always the signature that refuses.
            if off >= 32 {
                assert_eq!(r, Err(Error::BadSignature), "byte {off}");
            }
        }
    }
    // The counter, the identity, the signer key and the signature inside the section.
    for off in [
        s + 12,
        s + 15,
        s + 16,
        s + 31,
        s + 32,
        s + 50,
        s + 63,
        s + 64,
        s + 100,
        s + 127,
    ] {
        let mut b = signed().to_vec();
        b[off] ^= 0x40;
        let r = load_trusted(&b, &trusted());
        if (s + 32..s + 64).contains(&off) {
            // a changed signer key is no longer the trusted key
            assert!(
                matches!(r, Err(Error::UntrustedSigner { .. })),
                "{off}: {r:?}"
            );
        } else {
            // counter, identity and signature are all signed
            assert_eq!(r, Err(Error::BadSignature), "section byte {off}");
        }
    }
    // A tamperer who also puts the trusted key into the section still fails the signature.
    let mut b = sign_blob(unsigned(), &other_signing_key()).unwrap();
    b[s + 32..s + 64].copy_from_slice(&test_signing_key().public());
    assert_eq!(load_trusted(&b, &trusted()), Err(Error::BadSignature));
    // Dropping the signature section makes it unsigned, which the trusted loader refuses.
    assert_eq!(
        load_trusted(&signed()[..s], &trusted()),
        Err(Error::Unsigned)
    );
}

#[test]
fn malformed_signature_sections_are_typed_errors() {
    let s = signed_len();
    // Truncated at every length of the section, and one byte too long.
    for cut in s + 1..s + SIG_SECTION_LEN {
        let r = load_trusted(&signed()[..cut], &trusted());
        assert!(
            matches!(r, Err(Error::SignatureSection { .. })),
            "cut at {cut}: {r:?}"
        );
    }
    let mut long = signed().to_vec();
    long.push(0);
    assert!(matches!(
        load_trusted(&long, &trusted()),
        Err(Error::SignatureSection { .. })
    ));
    // Garbage in place of the section.
    let mut g = signed().to_vec();
    for (i, x) in g[s..].iter_mut().enumerate() {
        *x = (i as u8).wrapping_mul(37).wrapping_add(11);
    }
    assert!(matches!(
        load_trusted(&g, &trusted()),
        Err(Error::SignatureSection { .. })
    ));
    // Another hash algorithm or signature algorithm.
    for (at, v) in [(s + 9, 2u8), (s + 8, 2u8), (s + 9, 0u8)] {
        let mut b = signed().to_vec();
        b[at] = v;
        assert!(
            matches!(
                load_trusted(&b, &trusted()),
                Err(Error::UnsupportedSignature { .. })
            ),
            "algorithm byte {at} = {v}"
        );
    }
    // Reserved bytes.
    let mut r = signed().to_vec();
    r[s + 10] = 1;
    assert!(matches!(
        load_trusted(&r, &trusted()),
        Err(Error::SignatureSection { .. })
    ));
    // The untrusted loader also refuses a malformed section (it is not a valid blob).
    let a = AlignedBytes::from_slice(&g);
    assert!(matches!(
        Blob::parse(a.as_slice()),
        Err(Error::SignatureSection { .. })
    ));
}

#[test]
fn random_signature_sections_never_panic() {
    let s = signed_len();
    // Each mutation that keeps the framing valid costs a SHA-512 pass over the whole blob, so
    // this is a sample; the fuzz target `signed_blob` explores the section at length.
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..120 {
        let mut b = signed().to_vec();
        for _ in 0..(x % 5 + 1) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let i = s + (x as usize % SIG_SECTION_LEN);
            b[i] = (x >> 32) as u8;
        }
        let cut = if x.is_multiple_of(7) {
            b.len() - (x >> 40) as usize % 50
        } else {
            b.len()
        };
        let r = verify_trusted(&b[..cut], &Trust::keys(&trusted()));
        if r.is_ok() {
            assert_eq!(&b[..cut], signed(), "only the signed bytes verify");
        }
    }
}
