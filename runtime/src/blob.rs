//! The policy blob: what `wrist convert` writes and [`crate::Policy`] reads in place.
//!
//! ```text
//! offset            size  field
//! 0                 8     magic  b"WRISTPOL"
//! 8                 4     format version, u32 LE (= FORMAT_VERSION)
//! 12                4     header_len, u32 LE
//! 16                8     weights_offset, u64 LE (multiple of WEIGHT_ALIGN, ≥ 32 + header_len)
//! 24                8     weights_len, u64 LE
//! 32                H     header: postcard(Header), then Header::tensor_count × postcard(TensorEntry)
//! 32+H              ..    zero padding up to weights_offset
//! weights_offset    W     weight section: each tensor at a WEIGHT_ALIGN-aligned offset, little endian
//! weights_offset+W  4     CRC-32 (IEEE) of every preceding byte, u32 LE
//! weights_offset+W+4 108  optional: the signature section (see [`crate::signature`])
//! ```
//! The blob is exactly `weights_offset + weights_len + 4` bytes, or 108 more when signed. Tensor offsets are relative to
//! the weight section, ascending, non-overlapping, each `WEIGHT_ALIGN`-aligned, and the tensors
//! come in the order the runtime binds them (see [`crate::weights`]): the runtime checks each
//! tensor's name and shape against the one its config implies at that position. The blob must be
//! loaded at an address aligned to [`BLOB_ALIGN`] bytes (e.g. [`AlignedBlob`] for `include_bytes!`).
#![forbid(unsafe_code)]

use crate::config::{ModelConfig, Norm, MAX_CAMERAS, MAX_DDIM_STEPS};
use crate::crc::crc32;
use crate::error::{Error, Shape};
use crate::signature::{self, PublicKey, SignatureSection};
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"WRISTPOL";
/// The format version this runtime reads and `wrist convert` writes.
/// Version 2: layer weights packed in panels of 16 output channels ([`Layout::Panels`]).
/// Version 3: an optional Ed25519 signature section after the CRC ([`crate::signature`]).
/// Version 4: `encoder.winograd_layers`.
/// Version 5: `ImageConfig::resize`, linear / scaled_linear schedules, `v_prediction`, environment
/// state (`ModelConfig::env_state_dim`, `NormStats::env_state`).
/// Version 6: `encoder.backbone` (ResNet18/34/50/101/152 trunks).
pub const FORMAT_VERSION: u32 = 6;
/// Bytes before the header.
pub const PREAMBLE_LEN: usize = 32;
/// Alignment of the weight section and of every tensor in it.
pub const WEIGHT_ALIGN: usize = 64;
/// Required alignment of the blob's first byte in memory.
pub const BLOB_ALIGN: usize = 4;
/// Largest header accepted.
pub const MAX_HEADER_LEN: usize = 1 << 20;
/// Largest arena a blob may ask for.
pub const MAX_ARENA_BYTES: u64 = 1 << 30;
/// Most tensors a blob may hold.
pub const MAX_TENSORS: u32 = 4096;

/// A blob embedded with `include_bytes!` at the alignment the runtime needs:
/// `static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("policy.blob"));`
#[repr(C, align(64))]
pub struct AlignedBlob<T: ?Sized>(pub T);

/// Element type of a stored tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DType {
    /// IEEE binary32, little endian.
    F32,
    /// IEEE binary16, little endian (weights only; converted to f32 inside the kernels).
    F16,
    /// Signed 8-bit, symmetric per-output-channel: value = q · scale\[channel\]; the scales are
    /// the next tensor, `<name>.scale` (F32, one per output channel). Weights only.
    I8,
}

impl DType {
    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
            DType::I8 => 1,
        }
    }
}

/// How a tensor's elements are ordered in the weight section.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Layout {
    /// Row-major in the logical shape (biases, norms, tables).
    Plain,
    /// A layer weight (or its i8 scales) in panels of 16 output channels along `axis`, the
    /// channel count zero-padded to whole panels: see [`crate::weights::packed_index`]. The
    /// stored element count is `numel / shape[axis] · ⌈shape[axis] / 16⌉ · 16`.
    Panels {
        /// Output-channel axis of the logical shape.
        axis: u8,
    },
}

/// One fixed DDIM step (eta = 0), with every scalar precomputed in float32 exactly as diffusers
/// computes it from 0-d float32 tensors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DdimStep {
    /// The training timestep t the UNet is called with.
    pub timestep: u32,
    /// ᾱ_t.
    pub alpha_prod: f32,
    /// ᾱ_prev (1 when prev < 0, `set_alpha_to_one`).
    pub alpha_prod_prev: f32,
    /// (ᾱ_t)^0.5.
    pub sqrt_alpha_prod: f32,
    /// (1 − ᾱ_t)^0.5.
    pub sqrt_beta_prod: f32,
    /// (ᾱ_prev)^0.5.
    pub sqrt_alpha_prod_prev: f32,
    /// (1 − ᾱ_prev − σ²)^0.5 with σ = 0: the coefficient of ε in the direction term.
    pub direction_coef: f32,
}

/// The fixed sampling schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DdimSchedule {
    /// `num_train_timesteps` of the training scheduler.
    pub num_train_timesteps: u32,
    /// Steps in the order they run.
    pub steps: Vec<DdimStep, MAX_DDIM_STEPS>,
}

/// Normalisation statistics of the inputs and the action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    /// Each camera's image statistics, in camera order: per channel (3 values) or identity.
    pub images: Vec<Norm, MAX_CAMERAS>,
    /// Robot state.
    pub state: Norm,
    /// Action (applied inversely to the model's output).
    pub action: Norm,
    /// Environment state (identity when the model has none).
    pub env_state: Norm,
}

/// Longest camera key a blob can name.
pub const CAMERA_KEY_LEN: usize = 64;

/// The postcard header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Model configuration.
    pub model: ModelConfig,
    /// Normalisation statistics.
    pub norm: NormStats,
    /// The cameras' feature keys (`observation.images.<name>`), in the model's camera order:
    /// observations carry their frames in this order.
    pub cameras: Vec<heapless::String<CAMERA_KEY_LEN>, MAX_CAMERAS>,
    /// DDIM schedule.
    pub schedule: DdimSchedule,
    /// Arena bytes `Policy::new` needs (the memory plan of [`crate::arena`]).
    pub arena_bytes: u64,
    /// Entries in the tensor table that follows.
    pub tensor_count: u32,
}

/// One entry of the tensor table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TensorEntry<'a> {
    /// The tensor's name (LeRobot's state_dict key without `diffusion.`, or a derived name).
    pub name: &'a str,
    /// Element type.
    pub dtype: DType,
    /// Element order (the shape stays the logical PyTorch shape).
    pub layout: Layout,
    /// Shape, unused trailing dimensions 0 (rank = number of leading non-zero entries).
    pub shape: Shape,
    /// Byte offset in the weight section.
    pub offset: u64,
    /// Byte length.
    pub len: u64,
}

impl TensorEntry<'_> {
    /// Number of elements.
    pub fn numel(&self) -> u64 {
        let r = rank(&self.shape);
        self.shape[..r].iter().map(|&d| d as u64).product()
    }
}

/// Rank of a stored shape.
pub fn rank(s: &Shape) -> usize {
    s.iter().position(|&d| d == 0).unwrap_or(4)
}

/// Packs a shape of at most 4 dimensions into the stored form.
pub fn pack_shape(dims: &[usize]) -> Option<Shape> {
    if dims.len() > 4 || dims.iter().any(|&d| d == 0 || d > u32::MAX as usize) {
        return None;
    }
    let mut s = [0u32; 4];
    for (o, &d) in s.iter_mut().zip(dims) {
        *o = d as u32;
    }
    Some(s)
}

/// A parsed, checksummed, validated blob, borrowing its bytes.
#[derive(Clone, Debug)]
pub struct Blob<'a> {
    /// The decoded header.
    pub header: Header,
    table: &'a [u8],
    weights: &'a [u8],
    total_len: usize,
    signature: Option<SignatureSection>,
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

fn decode_err(e: postcard::Error) -> Error {
    use postcard::Error as P;
    Error::HeaderDecode(match e {
        P::DeserializeUnexpectedEnd => "unexpected end of header",
        P::DeserializeBadVarint => "bad varint",
        P::DeserializeBadBool => "bad bool",
        P::DeserializeBadChar => "bad char",
        P::DeserializeBadUtf8 => "bad utf-8 in a name",
        P::DeserializeBadOption => "bad option tag",
        P::DeserializeBadEnum => "bad enum tag",
        P::DeserializeBadEncoding => "bad encoding",
        _ => "malformed header",
    })
}

impl<'a> Blob<'a> {
    /// Reads the preamble, checks magic, version, section bounds, alignment and the CRC, decodes
    /// the header, validates every header field and the whole tensor table.
    ///
    /// ```
    /// use wrist_runtime::blob::Blob;
    /// use wrist_runtime::Error;
    /// # use wrist_runtime::blob::AlignedBlob;
    /// # static BLOB: &AlignedBlob<[u8]> = &AlignedBlob(*include_bytes!("../fixtures/tiny-state.blob"));
    /// let b = Blob::parse(&BLOB.0)?;
    /// let m = &b.header.model;
    /// assert_eq!((m.n_obs_steps, m.horizon, m.n_action_steps), (2, 16, 8));
    /// assert!(b.signature().is_some()); // signed (checked by `verify_trusted`, not here)
    /// assert!(b.tensors().count() > 0);
    ///
    /// // One changed byte fails the checksum before anything else is read.
    /// let mut bad = AlignedBlob([0u8; 117_644]);
    /// bad.0.copy_from_slice(&BLOB.0);
    /// bad.0[200] ^= 1;
    /// assert!(matches!(Blob::parse(&bad.0), Err(Error::Checksum { .. })));
    /// # Ok::<(), Error>(())
    /// ```
    pub fn parse(bytes: &'a [u8]) -> Result<Self, Error> {
        let fr = framing(bytes)?;
        let n = fr.signed_len;
        let stored = u32_at(bytes, n - 4);
        let computed = crc32(&bytes[..n - 4]);
        if stored != computed {
            return Err(Error::Checksum { stored, computed });
        }
        if !(bytes.as_ptr() as usize).is_multiple_of(BLOB_ALIGN) {
            return Err(Error::Misaligned {
                what: "blob",
                align: BLOB_ALIGN as u32,
            });
        }
        let mut blob = Self::parse_sections(
            &bytes[PREAMBLE_LEN..fr.header_end],
            &bytes[fr.weights_offset..fr.weights_end],
            n,
        )?;
        blob.signature = fr.signature;
        Ok(blob)
    }

    /// Validates a header (postcard header + tensor table) and a weight section given
    /// separately, without the preamble or checksum: the checks [`Blob::parse`] makes after the
    /// CRC. For fuzzing the validation and for tools that already verified the container.
    pub fn from_sections(header_bytes: &'a [u8], weights: &'a [u8]) -> Result<Self, Error> {
        let total = PREAMBLE_LEN + header_bytes.len() + weights.len() + 4;
        Self::parse_sections(header_bytes, weights, total)
    }

    fn parse_sections(
        header_bytes: &'a [u8],
        weights: &'a [u8],
        total_len: usize,
    ) -> Result<Self, Error> {
        let (header, table) =
            postcard::take_from_bytes::<Header>(header_bytes).map_err(decode_err)?;
        validate_header(&header)?;
        let blob = Blob {
            header,
            table,
            weights,
            total_len,
            signature: None,
        };
        // Walk the whole table once: every entry decodes, lies in the section, is aligned,
        // ascending and of the length its shape implies; nothing is left over.
        let mut end = 0u64;
        let mut count = 0u32;
        let mut it = blob.tensors();
        for e in &mut it {
            let e = e?;
            let idx = count;
            let r = rank(&e.shape);
            if r == 0 || e.shape[r..].iter().any(|&d| d != 0) {
                return Err(Error::TensorBounds { index: idx });
            }
            let numel = e.shape[..r]
                .iter()
                .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64))
                .ok_or(Error::TensorBounds { index: idx })?;
            let stored = match e.layout {
                Layout::Plain => numel,
                Layout::Panels { axis } => {
                    let a = axis as usize;
                    if a >= r {
                        return Err(Error::TensorBounds { index: idx });
                    }
                    let c = e.shape[a] as u64;
                    (numel / c)
                        .checked_mul(c.div_ceil(16) * 16)
                        .ok_or(Error::TensorBounds { index: idx })?
                }
            };
            let want_len = stored
                .checked_mul(e.dtype.size() as u64)
                .ok_or(Error::TensorBounds { index: idx })?;
            let stop = e
                .offset
                .checked_add(e.len)
                .ok_or(Error::TensorBounds { index: idx })?;
            if e.len != want_len
                || e.offset % WEIGHT_ALIGN as u64 != 0
                || e.offset < end
                || stop > weights.len() as u64
            {
                return Err(Error::TensorBounds { index: idx });
            }
            end = stop;
            count += 1;
        }
        if !it.rest.is_empty() {
            return Err(Error::HeaderDecode("bytes left after the tensor table"));
        }
        if count != blob.header.tensor_count {
            return Err(Error::TensorCount {
                expected: blob.header.tensor_count,
                got: count,
            });
        }
        Ok(blob)
    }

    /// The tensor table, decoded lazily (already validated by [`Blob::parse`]).
    pub fn tensors(&self) -> TensorIter<'a> {
        TensorIter {
            rest: self.table,
            left: self.header.tensor_count,
        }
    }

    /// The weight section.
    pub fn weights(&self) -> &'a [u8] {
        self.weights
    }

    /// The bytes of one tensor (entry from [`Blob::tensors`]).
    pub fn tensor_bytes(&self, e: &TensorEntry<'_>) -> &'a [u8] {
        &self.weights[e.offset as usize..(e.offset + e.len) as usize]
    }

    /// Blob length in bytes up to and including the CRC (without the signature section).
    pub fn total_len(&self) -> usize {
        self.total_len
    }

    /// The signature section, if the blob is signed. [`Blob::parse`] checks its framing only;
    /// [`verify_trusted`] checks the signature.
    pub fn signature(&self) -> Option<&SignatureSection> {
        self.signature.as_ref()
    }
}

/// Where a blob's sections are, from its preamble.
#[derive(Clone, Copy, Debug)]
pub struct Framing {
    /// End of the postcard header (32 + header_len).
    pub header_end: usize,
    /// Start of the weight section.
    pub weights_offset: usize,
    /// End of the weight section.
    pub weights_end: usize,
    /// Bytes up to and including the CRC: what the CRC (minus its own 4 bytes) and the signature
    /// cover.
    pub signed_len: usize,
    /// The signature section, when present (framing and algorithm ids checked).
    pub signature: Option<SignatureSection>,
}

/// Reads the preamble: magic, version, section bounds, and the signature section's framing.
/// Checks no CRC, hash or signature.
pub fn framing(bytes: &[u8]) -> Result<Framing, Error> {
    let got = bytes.len() as u64;
    if bytes.len() < PREAMBLE_LEN + 4 {
        return Err(Error::Truncated {
            what: "preamble",
            needed: (PREAMBLE_LEN + 4) as u64,
            got,
        });
    }
    if bytes[..8] != MAGIC {
        return Err(Error::BadMagic);
    }
    let version = u32_at(bytes, 8);
    if version != FORMAT_VERSION {
        return Err(Error::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let header_len = u32_at(bytes, 12) as u64;
    let weights_offset = u64_at(bytes, 16);
    let weights_len = u64_at(bytes, 24);
    if header_len > MAX_HEADER_LEN as u64 {
        return Err(Error::InvalidField {
            field: "header_len",
            reason: "larger than 1 MiB",
        });
    }
    let header_end = PREAMBLE_LEN as u64 + header_len;
    if header_end > got {
        return Err(Error::Truncated {
            what: "header",
            needed: header_end,
            got,
        });
    }
    if weights_offset < header_end || !weights_offset.is_multiple_of(WEIGHT_ALIGN as u64) {
        return Err(Error::InvalidField {
            field: "weights_offset",
            reason: "must follow the header and be a multiple of 64",
        });
    }
    let total = weights_offset
        .checked_add(weights_len)
        .and_then(|v| v.checked_add(4))
        .ok_or(Error::InvalidField {
            field: "weights_len",
            reason: "overflows",
        })?;
    if total > got {
        return Err(Error::Truncated {
            what: "weight section and checksum",
            needed: total,
            got,
        });
    }
    // `total ≤ got = bytes.len()`, so every offset below fits a usize.
    let signed_len = total as usize;
    let signature = if signed_len == bytes.len() {
        None
    } else {
        Some(SignatureSection::parse(&bytes[signed_len..])?)
    };
    Ok(Framing {
        header_end: header_end as usize,
        weights_offset: weights_offset as usize,
        weights_end: (weights_offset + weights_len) as usize,
        signed_len,
        signature,
    })
}

/// What a device trusts: the keys whose blobs it runs, the keys it has revoked, the lowest
/// security counter it accepts, and optionally the one policy identity it runs. A device stores
/// `min_counter` in memory an update cannot lower (OTP fuses, a monotonic counter, a TPM NV
/// index) and raises it when it commits to a newer blob: see docs/signing.md.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Trust<'k> {
    /// The trusted signers.
    pub keys: &'k [PublicKey],
    /// Signers refused even when listed in `keys` (a key that leaked, say).
    pub revoked: &'k [PublicKey],
    /// Blobs whose signed security counter is below this are refused ([`Error::Rollback`]).
    pub min_counter: u32,
    /// When set, blobs signed for another policy identity are refused ([`Error::WrongPolicy`]).
    pub policy_id: Option<signature::PolicyId>,
}

impl<'k> Trust<'k> {
    /// Trust in `keys`, none revoked, any counter, any policy identity.
    pub const fn keys(keys: &'k [PublicKey]) -> Self {
        Trust {
            keys,
            revoked: &[],
            min_counter: 0,
            policy_id: None,
        }
    }
    /// The same trust with a minimum security counter.
    pub const fn min_counter(mut self, min_counter: u32) -> Self {
        self.min_counter = min_counter;
        self
    }
    /// The same trust with revoked keys.
    pub const fn revoked(mut self, revoked: &'k [PublicKey]) -> Self {
        self.revoked = revoked;
        self
    }
    /// The same trust, for one policy identity only.
    pub const fn policy(mut self, id: signature::PolicyId) -> Self {
        self.policy_id = Some(id);
        self
    }
}

/// Checks that `bytes` is a blob signed by a key of `trust` that is not revoked, that no byte
/// of it changed since it was signed, that its signed security counter is at least the
/// device's minimum and (when `trust` names one) that it is signed for the device's policy
/// identity. Refuses an unsigned blob ([`Error::Unsigned`]), a revoked signer
/// ([`Error::RevokedSigner`]), a blob signed by another key ([`Error::UntrustedSigner`]), any
/// altered byte ([`Error::BadSignature`]), an older blob ([`Error::Rollback`]) and another
/// policy ([`Error::WrongPolicy`]); a malformed preamble or signature section gets the error
/// [`framing`] gives. The counter and identity are read only after the signature verified.
/// Returns the verified signature section.
///
/// Reads the blob once, in place (SHA-512 over every byte before the signature section, then one
/// Ed25519 verification): no memory beyond a few hundred bytes of stack. Checks no CRC or header
/// field; [`Blob::parse`] does (`crate::Policy::new_trusted` runs both).
pub fn verify_trusted(bytes: &[u8], trust: &Trust<'_>) -> Result<SignatureSection, Error> {
    let fr = framing(bytes)?;
    let section = fr.signature.ok_or(Error::Unsigned)?;
    let key_id = signature::key_id(&section.signer);
    if trust.revoked.contains(&section.signer) {
        return Err(Error::RevokedSigner { key_id });
    }
    if !trust.keys.contains(&section.signer) {
        return Err(Error::UntrustedSigner { key_id });
    }
    signature::verify(&bytes[..fr.signed_len], &section)?;
    if section.security_counter < trust.min_counter {
        return Err(Error::Rollback {
            counter: section.security_counter,
            minimum: trust.min_counter,
        });
    }
    if let Some(id) = trust.policy_id {
        if section.policy_id != id {
            return Err(Error::WrongPolicy);
        }
    }
    Ok(section)
}

/// Bytes of `bytes` that a signature section would follow: the blob up to and including its CRC
/// (the whole blob when unsigned). For signing tools.
pub fn signed_part(bytes: &[u8]) -> Result<&[u8], Error> {
    let fr = framing(bytes)?;
    Ok(&bytes[..fr.signed_len])
}

/// Iterator over the tensor table.
#[derive(Clone, Debug)]
pub struct TensorIter<'a> {
    rest: &'a [u8],
    left: u32,
}

impl<'a> Iterator for TensorIter<'a> {
    type Item = Result<TensorEntry<'a>, Error>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        match postcard::take_from_bytes::<TensorEntry<'a>>(self.rest) {
            Ok((e, rest)) => {
                self.rest = rest;
                Some(Ok(e))
            }
            Err(e) => {
                self.left = 0;
                Some(Err(decode_err(e)))
            }
        }
    }
}

fn bad(field: &'static str, reason: &'static str) -> Error {
    Error::InvalidField { field, reason }
}

fn check_norm(n: &Norm, field: &'static str, len: usize) -> Result<(), Error> {
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    match n {
        Norm::Identity => Ok(()),
        Norm::MeanStd { mean, std, eps } => {
            if mean.len() != len || std.len() != len {
                return Err(bad(field, "statistics have the wrong length"));
            }
            if !finite(mean) || !finite(std) || !eps.is_finite() {
                return Err(Error::NonFiniteWeight { what: field });
            }
            if std.iter().any(|&s| s + eps == 0.0) {
                return Err(bad(field, "std + eps is zero"));
            }
            Ok(())
        }
        Norm::MinMax { min, max, eps } => {
            if min.len() != len || max.len() != len {
                return Err(bad(field, "statistics have the wrong length"));
            }
            if !finite(min) || !finite(max) || !eps.is_finite() {
                return Err(Error::NonFiniteWeight { what: field });
            }
            if *eps == 0.0 && min.iter().zip(max.iter()).any(|(a, b)| a == b) {
                return Err(bad(field, "max == min with eps 0"));
            }
            Ok(())
        }
        Norm::Quantiles {
            q01: lo,
            q99: hi,
            eps,
        }
        | Norm::Quantile10 {
            q10: lo,
            q90: hi,
            eps,
        } => {
            if lo.len() != len || hi.len() != len {
                return Err(bad(field, "statistics have the wrong length"));
            }
            if !finite(lo) || !finite(hi) || !eps.is_finite() {
                return Err(Error::NonFiniteWeight { what: field });
            }
            if *eps == 0.0 && lo.iter().zip(hi.iter()).any(|(a, b)| a == b) {
                return Err(bad(field, "upper quantile == lower quantile with eps 0"));
            }
            Ok(())
        }
    }
}

/// Checks every header field (config limits, statistics, schedule).
pub fn validate_header(h: &Header) -> Result<(), Error> {
    h.model
        .validate()
        .map_err(|(field, reason)| bad(field, reason))?;
    let m = &h.model;
    if h.cameras.len() != m.n_cameras as usize {
        return Err(bad("cameras", "one key per camera"));
    }
    for (i, k) in h.cameras.iter().enumerate() {
        if k.is_empty() || h.cameras[..i].contains(k) {
            return Err(bad("cameras", "keys must be non-empty and distinct"));
        }
    }
    if h.norm.images.len() != m.n_cameras as usize {
        return Err(bad("norm.images", "one image statistics entry per camera"));
    }
    for n in &h.norm.images {
        check_norm(n, "norm.images", crate::config::IMAGE_CHANNELS)?;
    }
    check_norm(&h.norm.state, "norm.state", m.state_dim as usize)?;
    check_norm(&h.norm.action, "norm.action", m.action_dim as usize)?;
    check_norm(
        &h.norm.env_state,
        "norm.env_state",
        m.env_state_dim as usize,
    )?;
    let s = &h.schedule;
    if s.steps.is_empty() {
        return Err(bad("schedule.steps", "empty"));
    }
    if s.num_train_timesteps == 0 || s.num_train_timesteps > 100_000 {
        return Err(bad("schedule.num_train_timesteps", "must be in 1..=100000"));
    }
    let mut prev_t = u32::MAX;
    for st in &s.steps {
        if st.timestep >= s.num_train_timesteps || st.timestep >= prev_t {
            return Err(bad(
                "schedule.steps",
                "timesteps must be below num_train_timesteps and strictly decreasing",
            ));
        }
        prev_t = st.timestep;
        let vals = [
            st.alpha_prod,
            st.alpha_prod_prev,
            st.sqrt_alpha_prod,
            st.sqrt_beta_prod,
            st.sqrt_alpha_prod_prev,
            st.direction_coef,
        ];
        if vals.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(bad(
                "schedule.steps",
                "coefficients must be finite and non-negative",
            ));
        }
        if st.sqrt_alpha_prod == 0.0 || st.sqrt_beta_prod == 0.0 {
            return Err(bad(
                "schedule.steps",
                "sqrt(alpha_prod) and sqrt(1-alpha_prod) must be positive",
            ));
        }
    }
    if h.tensor_count > MAX_TENSORS {
        return Err(bad("tensor_count", "more than 4096 tensors"));
    }
    if h.arena_bytes > MAX_ARENA_BYTES {
        return Err(bad("arena_bytes", "larger than 1 GiB"));
    }
    if h.arena_bytes != crate::arena::plan(m).total_bytes as u64 {
        return Err(bad(
            "arena_bytes",
            "does not match this runtime's memory plan for the config",
        ));
    }
    Ok(())
}
