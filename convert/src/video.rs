//! Frames from the MP4 files of LeRobot video datasets: an ISO BMFF (MP4) demuxer for the one
//! video track LeRobot writes, AV1 decoding with `rav1d` (a Rust port of dav1d) and the
//! YUV → RGB conversion.
//!
//! LeRobot (0.6, 0.7) encodes cameras with `libsvtav1` by default: AV1 in MP4, `yuv420p`, a
//! keyframe every 2 frames, the episodes of a chunk concatenated into one file. This module
//! reads what that needs: the sample table (`stts`/`ctts` timestamps, `stsc`/`stco`/`co64`
//! chunk offsets, `stsz` sizes, `stss` sync samples), the `mdhd` timescale, the first `elst`
//! entry's media time, and the `av01` sample entry (its `av1C` configuration OBUs). Other codecs
//! (H.264, HEVC, VP9) are refused by name, as are 10-bit and non-4:2:0 pictures.
//!
//! RGB follows libswscale's conversion of a `yuv420p` frame to `rgb24` at the same size, as
//! LeRobot's decoders call it (PyAV's `to_ndarray(format="rgb24")`): BT.601 coefficients
//! (BT.709 where the sequence header says so), limited range unless the sequence header says
//! full, each chroma sample used for its 2×2 luma block, in the fixed-point arithmetic of
//! libswscale's x86 SIMD converter ([`yuv420_to_rgb`]): LeRobot's frames, bit for bit, on x86_64.
//!
//! Every read is bounds-checked: a truncated or corrupt file is a [`VideoError`], never a
//! panic.

use std::ffi::c_int;
use std::ptr::NonNull;
use thiserror::Error;

/// Why a video could not be read.
#[derive(Debug, Error, PartialEq)]
pub enum VideoError {
    /// The file is not an MP4 this reader understands (truncated, corrupt, or missing a box).
    #[error("not a readable MP4: {0}")]
    Container(String),
    /// The video track is coded with a codec other than AV1.
    #[error("video codec `{0}` is not supported: wrist decodes AV1 (`av01`, LeRobot's default libsvtav1), re-encode with vcodec=libsvtav1 or store images")]
    Codec(String),
    /// The AV1 decoder refused the stream or its pictures.
    #[error("AV1 decoding failed: {0}")]
    Decode(String),
    /// No decoded frame lies within the tolerance of a requested timestamp.
    #[error("no frame within {tolerance_s} s of timestamp {timestamp_s} s (the track has {frames} frames, the last at {last_s} s)")]
    Timestamp {
        /// The requested time.
        timestamp_s: f64,
        /// The tolerance (LeRobot's `tolerance_s`).
        tolerance_s: f64,
        /// Frames in the track.
        frames: usize,
        /// The last frame's time.
        last_s: f64,
    },
}

fn bad(why: impl Into<String>) -> VideoError {
    VideoError::Container(why.into())
}

/// One coded sample (an AV1 temporal unit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sample {
    /// Byte offset in the file.
    pub offset: u64,
    /// Bytes.
    pub size: u32,
    /// Presentation time in `timescale` units (decode time + `ctts` − the edit list's media
    /// time).
    pub pts: i64,
    /// A sync sample (keyframe): decoding may start here.
    pub sync: bool,
}

/// The video track of an MP4 file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Track {
    /// The sample entry's four-character code (`av01`).
    pub codec: String,
    /// Width in pixels (from the sample entry).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Ticks per second of the sample times.
    pub timescale: u32,
    /// The samples in decode order.
    pub samples: Vec<Sample>,
    /// The `av1C` box's configuration OBUs (the sequence header), sent before the first sample.
    pub config_obus: Vec<u8>,
}

impl Track {
    /// Presentation time of sample `i` in seconds.
    pub fn time_s(&self, i: usize) -> f64 {
        self.samples[i].pts as f64 / self.timescale as f64
    }
}

/// A bounds-checked big-endian reader over one box's payload.
#[derive(Clone, Copy)]
struct Rd<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Rd<'a> {
    fn new(b: &'a [u8]) -> Self {
        Rd { b, at: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], VideoError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| bad("a box is shorter than its fields"))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, VideoError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, VideoError> {
        let s = self.take(2)?;
        Ok(u16::from_be_bytes([s[0], s[1]]))
    }
    fn u32(&mut self) -> Result<u32, VideoError> {
        let s = self.take(4)?;
        Ok(u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn u64(&mut self) -> Result<u64, VideoError> {
        let s = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(u64::from_be_bytes(a))
    }
    fn rest(&self) -> &'a [u8] {
        &self.b[self.at..]
    }
}

/// A box: its four-character code and payload.
type Mp4Box<'a> = ([u8; 4], &'a [u8]);

/// The boxes directly inside `b`.
fn boxes(b: &[u8]) -> Result<Vec<Mp4Box<'_>>, VideoError> {
    let mut out = Vec::new();
    let mut r = Rd::new(b);
    while r.at < b.len() {
        let start = r.at;
        let size = r.u32()? as u64;
        let mut kind = [0u8; 4];
        kind.copy_from_slice(r.take(4)?);
        let (size, header) = match size {
            1 => (r.u64()?, 16u64),
            0 => ((b.len() - start) as u64, 8),
            s => (s, 8),
        };
        if size < header {
            return Err(bad(format!(
                "box `{}` has a size below its header",
                fourcc(&kind)
            )));
        }
        let len = usize::try_from(size - header).map_err(|_| bad("box too large"))?;
        out.push((kind, r.take(len)?));
    }
    Ok(out)
}

fn fourcc(k: &[u8; 4]) -> String {
    k.iter()
        .map(|&c| if c.is_ascii_graphic() { c as char } else { '?' })
        .collect()
}

fn child<'a>(b: &'a [u8], kind: &[u8; 4]) -> Result<&'a [u8], VideoError> {
    boxes(b)?
        .into_iter()
        .find(|(k, _)| k == kind)
        .map(|(_, p)| p)
        .ok_or_else(|| bad(format!("no `{}` box", fourcc(kind))))
}

fn opt_child<'a>(b: &'a [u8], kind: &[u8; 4]) -> Result<Option<&'a [u8]>, VideoError> {
    Ok(boxes(b)?
        .into_iter()
        .find(|(k, _)| k == kind)
        .map(|(_, p)| p))
}

/// A full box's payload after its version and flags: (version, rest).
fn full(b: &[u8]) -> Result<(u8, Rd<'_>), VideoError> {
    let mut r = Rd::new(b);
    let v = r.u8()?;
    r.take(3)?;
    Ok((v, r))
}

/// Entries of a table box, refusing counts the payload cannot hold (`entry` bytes each).
fn count(r: &mut Rd<'_>, entry: usize) -> Result<usize, VideoError> {
    let n = r.u32()? as usize;
    if n.saturating_mul(entry) > r.rest().len() {
        return Err(bad("a sample table counts more entries than it holds"));
    }
    Ok(n)
}

/// Parses the MP4 file `file` and returns its first video track.
pub fn parse_mp4(file: &[u8]) -> Result<Track, VideoError> {
    let moov = child(file, b"moov")?;
    for (k, trak) in boxes(moov)? {
        if &k != b"trak" {
            continue;
        }
        let mdia = child(trak, b"mdia")?;
        let (_, mut h) = full(child(mdia, b"hdlr")?)?;
        h.u32()?;
        if h.take(4)? != b"vide" {
            continue;
        }
        return parse_track(trak, mdia);
    }
    Err(bad("no video track"))
}

fn parse_track(trak: &[u8], mdia: &[u8]) -> Result<Track, VideoError> {
    let (v, mut r) = full(child(mdia, b"mdhd")?)?;
    let timescale = if v == 1 {
        r.take(16)?;
        r.u32()?
    } else {
        r.take(8)?;
        r.u32()?
    };
    if timescale == 0 {
        return Err(bad("mdhd timescale is 0"));
    }
    // the first edit's media time: where presentation starts
    let mut shift = 0i64;
    if let Some(edts) = opt_child(trak, b"edts")? {
        if let Some(elst) = opt_child(edts, b"elst")? {
            let (v, mut r) = full(elst)?;
            if r.u32()? > 0 {
                let media_time = if v == 1 {
                    r.u64()?;
                    r.u64()? as i64
                } else {
                    r.u32()?;
                    r.u32()? as i32 as i64
                };
                if media_time > 0 {
                    shift = media_time;
                }
            }
        }
    }
    let stbl = child(child(mdia, b"minf")?, b"stbl")?;

    // sample entry
    let (_, mut r) = full(child(stbl, b"stsd")?)?;
    if r.u32()? == 0 {
        return Err(bad("stsd has no sample entry"));
    }
    let entries = boxes(r.rest())?;
    let (code, entry) = entries
        .first()
        .ok_or_else(|| bad("stsd has no sample entry"))?;
    let codec = fourcc(code);
    if code != b"av01" {
        return Err(VideoError::Codec(codec));
    }
    // VisualSampleEntry: 6 reserved, 2 data_reference_index, 16 pre-defined/reserved,
    // width, height, then 50 bytes to the child boxes
    let mut e = Rd::new(entry);
    e.take(24)?;
    let width = e.u16()? as u32;
    let height = e.u16()? as u32;
    e.take(50)?;
    let av1c = child(e.rest(), b"av1C")?;
    if av1c.len() < 4 || av1c[0] & 0x7f != 1 {
        return Err(bad(
            "av1C is not an AV1CodecConfigurationRecord (version 1)",
        ));
    }
    let config_obus = av1c[4..].to_vec();

    // decode times
    let (_, mut r) = full(child(stbl, b"stts")?)?;
    let mut dts = Vec::new();
    let mut t = 0i64;
    for _ in 0..count(&mut r, 8)? {
        let (n, d) = (r.u32()?, r.u32()? as i64);
        if dts.len() + n as usize > 1 << 24 {
            return Err(bad("more than 16M samples"));
        }
        for _ in 0..n {
            dts.push(t);
            t += d;
        }
    }
    let n = dts.len();
    // composition offsets (none for AV1 as LeRobot writes it)
    let mut pts = dts;
    if let Some(ctts) = opt_child(stbl, b"ctts")? {
        let (v, mut r) = full(ctts)?;
        let mut i = 0usize;
        for _ in 0..count(&mut r, 8)? {
            let (k, off) = (r.u32()? as usize, r.u32()?);
            let off = if v == 1 {
                off as i32 as i64
            } else {
                off as i64
            };
            for _ in 0..k {
                let p = pts
                    .get_mut(i)
                    .ok_or_else(|| bad("ctts covers more samples than stts"))?;
                *p += off;
                i += 1;
            }
        }
    }
    // sizes
    let (_, mut r) = full(child(stbl, b"stsz")?)?;
    let fixed = r.u32()?;
    let sn = r.u32()? as usize;
    if sn != n {
        return Err(bad(format!("stsz has {sn} samples, stts {n}")));
    }
    let sizes: Vec<u32> = if fixed != 0 {
        vec![fixed; n]
    } else {
        if n.saturating_mul(4) > r.rest().len() {
            return Err(bad("stsz is shorter than its sample count"));
        }
        (0..n).map(|_| r.u32()).collect::<Result<_, _>>()?
    };
    // chunk offsets
    let chunk_offsets: Vec<u64> = match opt_child(stbl, b"stco")? {
        Some(b) => {
            let (_, mut r) = full(b)?;
            let k = count(&mut r, 4)?;
            (0..k)
                .map(|_| r.u32().map(u64::from))
                .collect::<Result<_, _>>()?
        }
        None => {
            let (_, mut r) = full(child(stbl, b"co64")?)?;
            let k = count(&mut r, 8)?;
            (0..k).map(|_| r.u64()).collect::<Result<_, _>>()?
        }
    };
    // samples per chunk: (first chunk, 1-based; samples per chunk)
    let (_, mut r) = full(child(stbl, b"stsc")?)?;
    let runs: Vec<(u32, u32)> = (0..count(&mut r, 12)?)
        .map(|_| {
            let first = r.u32()?;
            let per = r.u32()?;
            r.u32()?;
            Ok((first, per))
        })
        .collect::<Result<_, VideoError>>()?;
    let mut offsets = Vec::with_capacity(n);
    for (ci, &base) in chunk_offsets.iter().enumerate() {
        let chunk = ci as u32 + 1;
        let per = runs
            .iter()
            .rev()
            .find(|(first, _)| *first <= chunk)
            .map(|r| r.1)
            .ok_or_else(|| bad("stsc does not cover the first chunk"))?;
        let mut at = base;
        for _ in 0..per {
            let i = offsets.len();
            if i == n {
                break;
            }
            offsets.push(at);
            at += sizes[i] as u64;
        }
    }
    if offsets.len() != n {
        return Err(bad(format!(
            "the chunk tables place {} of {n} samples",
            offsets.len()
        )));
    }
    // sync samples (all of them without stss)
    let mut sync = vec![true; n];
    if let Some(stss) = opt_child(stbl, b"stss")? {
        sync = vec![false; n];
        let (_, mut r) = full(stss)?;
        for _ in 0..count(&mut r, 4)? {
            let k = r.u32()? as usize;
            if k == 0 || k > n {
                return Err(bad("stss names a sample that does not exist"));
            }
            sync[k - 1] = true;
        }
    }
    let samples = (0..n)
        .map(|i| Sample {
            offset: offsets[i],
            size: sizes[i],
            pts: pts[i] - shift,
            sync: sync[i],
        })
        .collect();
    Ok(Track {
        codec,
        width,
        height,
        timescale,
        samples,
        config_obus,
    })
}

/// A decoded picture converted to RGB24 (HWC).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbFrame {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// H × W × 3 bytes.
    pub rgb: Vec<u8>,
}

/// libswscale's inverse YUV tables (`ff_yuv2rgb_coeffs`, 16-bit fixed point): crv, cbu, cgu,
/// cgv for BT.601 and BT.709.
const BT601: [i64; 4] = [104597, 132201, 25675, 53279];
const BT709: [i64; 4] = [117489, 138438, 13975, 34925];

/// Converts one 8-bit 4:2:0 picture (planes with strides) to RGB24 as libswscale's x86 SIMD
/// `yuv420p` → `rgb24` converter does (the path PyAV and torchcodec take on x86_64): the
/// coefficients of `ff_yuv2rgb_c_init_tables` rounded to 13-bit (`roundToInt16(c · 2¹³)`),
/// Y, U, V scaled by 8 and offset, multiplied with `pmulhw` (the high 16 bits of the product,
/// rounded down), summed, and saturated to 0..255; each chroma sample serves its 2×2 block.
/// Bit-identical to LeRobot 0.6.1's decoded frames on the fixture (`tests/tests/video_dataset.rs`).
#[allow(clippy::too_many_arguments)]
pub fn yuv420_to_rgb(
    y: &[u8],
    y_stride: usize,
    u: &[u8],
    v: &[u8],
    uv_stride: usize,
    width: usize,
    height: usize,
    bt709: bool,
    full_range: bool,
) -> Vec<u8> {
    let [crv, cbu, cgu, cgv] = if bt709 { BT709 } else { BT601 };
    let (mut crv, mut cbu, mut cgu, mut cgv) = (crv, cbu, -cgu, -cgv);
    let (cy, oy) = if full_range {
        // C's integer division truncates toward zero, as Rust's does
        crv = crv * 224 / 255;
        cbu = cbu * 224 / 255;
        cgu = cgu * 224 / 255;
        cgv = cgv * 224 / 255;
        (1i64 << 16, 0i64)
    } else {
        ((1i64 << 16) * 255 / 219, 16i64 << 16)
    };
    let r16 = |x: i64| (x + (1 << 15)) >> 16;
    let (yc, vr, ub, ug, vg, yo) = (
        r16(cy << 13),
        r16(crv << 13),
        r16(cbu << 13),
        r16(cgu << 13),
        r16(cgv << 13),
        r16(oy << 3),
    );
    // pmulhw: the high half of the 32-bit product, rounded down
    let mulhi = |a: i64, b: i64| (a * b) >> 16;
    let mut out = vec![0u8; width * height * 3];
    for r in 0..height {
        for c in 0..width {
            let yy = mulhi(y[r * y_stride + c] as i64 * 8 - yo, yc);
            let ci = (r / 2) * uv_stride + c / 2;
            let (uu, vv) = (u[ci] as i64 * 8 - 1024, v[ci] as i64 * 8 - 1024);
            let o = (r * width + c) * 3;
            out[o] = (yy + mulhi(vv, vr)).clamp(0, 255) as u8;
            out[o + 1] = (yy + mulhi(uu, ug) + mulhi(vv, vg)).clamp(0, 255) as u8;
            out[o + 2] = (yy + mulhi(uu, ub)).clamp(0, 255) as u8;
        }
    }
    out
}

/// Decodes the frames of `track` (in `file`) nearest to each of `timestamps_s` (seconds), each
/// within `tolerance_s` (LeRobot's `tolerance_s`, 1e-4 s by default), as RGB24, in the order
/// asked. Decoding starts at the sync sample before each requested frame (or continues from
/// the frame before it).
pub fn decode_frames(
    file: &[u8],
    track: &Track,
    timestamps_s: &[f64],
    tolerance_s: f64,
) -> Result<Vec<RgbFrame>, VideoError> {
    let n = track.samples.len();
    if n == 0 {
        return Err(bad("the video track has no samples"));
    }
    // the sample for each request
    let mut want = Vec::with_capacity(timestamps_s.len());
    for &t in timestamps_s {
        let (i, d) = (0..n)
            .map(|i| (i, (track.time_s(i) - t).abs()))
            .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
        // (a NaN timestamp is never within the tolerance)
        if d.is_nan() || d >= tolerance_s {
            return Err(VideoError::Timestamp {
                timestamp_s: t,
                tolerance_s,
                frames: n,
                last_s: track.time_s(n - 1),
            });
        }
        want.push(i);
    }
    let mut order: Vec<usize> = (0..want.len()).collect();
    order.sort_by_key(|&k| want[k]);
    let mut out: Vec<Option<RgbFrame>> = vec![None; want.len()];
    let mut dec = Decoder::new()?;
    // the next sample the decoder would take, if it has decoded the ones before it
    let mut next: Option<usize> = None;
    let mut config_sent = false;
    for k in order {
        let target = want[k];
        let start = (0..=target)
            .rev()
            .find(|&i| track.samples[i].sync)
            .unwrap_or(0);
        let from = match next {
            Some(nx) if nx <= target + 1 && nx > start => nx,
            _ => {
                dec.flush();
                config_sent = false;
                start
            }
        };
        let mut got: Option<RgbFrame> = None;
        if from > target {
            // the frame was decoded for an earlier request of the same sample
            got = out
                .iter()
                .zip(&want)
                .find(|(f, &w)| w == target && f.is_some())
                .and_then(|(f, _)| f.clone());
        }
        for i in from..=target {
            let s = track.samples[i];
            let lo = usize::try_from(s.offset).map_err(|_| bad("sample offset too large"))?;
            let bytes = lo
                .checked_add(s.size as usize)
                .and_then(|hi| file.get(lo..hi))
                .ok_or_else(|| bad(format!("sample {i} lies past the end of the file")))?;
            let mut unit = Vec::with_capacity(bytes.len() + track.config_obus.len());
            if !config_sent {
                unit.extend_from_slice(&track.config_obus);
                config_sent = true;
            }
            unit.extend_from_slice(bytes);
            for pic in dec.decode(&unit, i as i64)? {
                if pic.0 == target as i64 {
                    got = Some(pic.1);
                }
            }
        }
        if got.is_none() {
            for pic in dec.drain()? {
                if pic.0 == target as i64 {
                    got = Some(pic.1);
                }
            }
            // draining ends the stream: start again from a sync sample next time
            next = None;
        } else {
            next = Some(target + 1);
        }
        out[k] = Some(
            got.ok_or_else(|| VideoError::Decode(format!("sample {target} gave no picture")))?,
        );
    }
    Ok(out.into_iter().flatten().collect())
}

/// The rav1d decoder, through its dav1d C API (the crate's public interface).
struct Decoder {
    ctx: Option<rav1d::include::dav1d::dav1d::Dav1dContext>,
}

const EAGAIN: c_int = 11;

impl Decoder {
    #[allow(unsafe_code)]
    fn new() -> Result<Self, VideoError> {
        use rav1d::include::dav1d::dav1d::Dav1dSettings;
        use rav1d::src::lib::{dav1d_default_settings, dav1d_open};
        let mut s = std::mem::MaybeUninit::<Dav1dSettings>::uninit();
        // SAFETY: dav1d_default_settings writes a whole Dav1dSettings into `s`.
        let mut s = unsafe {
            dav1d_default_settings(NonNull::new_unchecked(s.as_mut_ptr()));
            s.assume_init()
        };
        // Two frame contexts: rav1d 1.1 with one (n_threads or max_frame_delay 1) aborts the
        // process on any decode error (its error path unwraps a header it already dropped,
        // inside an `extern "C"` function: memorysafety/rav1d#1497); with two, a corrupt
        // stream is an error. Pictures may then come out a frame late: each carries the
        // sample index it was sent with, and the stream is drained where one is missing.
        s.n_threads = 2;
        s.max_frame_delay = 2;
        let mut ctx = None;
        // SAFETY: both pointers are valid for the call; `ctx` receives the context.
        let r = unsafe { dav1d_open(Some(NonNull::from(&mut ctx)), Some(NonNull::from(&mut s))) };
        if r.0 != 0 || ctx.is_none() {
            return Err(VideoError::Decode(format!("dav1d_open: error {}", r.0)));
        }
        Ok(Decoder { ctx })
    }

    /// Sends one temporal unit (tagged `tag`) and returns the pictures it completes.
    #[allow(unsafe_code)]
    fn decode(&mut self, unit: &[u8], tag: i64) -> Result<Vec<(i64, RgbFrame)>, VideoError> {
        use rav1d::include::dav1d::data::Dav1dData;
        use rav1d::src::lib::{dav1d_data_create, dav1d_data_unref, dav1d_send_data};
        let mut out = Vec::new();
        if unit.is_empty() {
            return Ok(out);
        }
        let mut data = Dav1dData::default();
        // SAFETY: `data` is valid to write; the returned buffer has `unit.len()` bytes.
        let p = unsafe { dav1d_data_create(Some(NonNull::from(&mut data)), unit.len()) };
        if p.is_null() {
            return Err(VideoError::Decode("dav1d_data_create failed".into()));
        }
        // SAFETY: `p` points to `unit.len()` writable bytes owned by `data`.
        unsafe { std::ptr::copy_nonoverlapping(unit.as_ptr(), p, unit.len()) };
        data.m.timestamp = tag;
        let result = loop {
            // SAFETY: the context is open and `data` is a valid Dav1dData.
            let r = unsafe { dav1d_send_data(self.ctx, Some(NonNull::from(&mut data))) };
            if r.0 != 0 && r.0 != -EAGAIN {
                break Err(VideoError::Decode(format!(
                    "dav1d_send_data: error {}",
                    r.0
                )));
            }
            match self.pictures(&mut out) {
                Err(e) => break Err(e),
                Ok(()) if data.sz == 0 => break Ok(()),
                Ok(()) if r.0 == -EAGAIN => continue,
                Ok(()) => continue,
            }
        };
        if data.sz > 0 {
            // SAFETY: `data` still holds its buffer; unref releases it.
            unsafe { dav1d_data_unref(Some(NonNull::from(&mut data))) };
        }
        result.map(|()| out)
    }

    /// Returns the pictures still inside the decoder (end of stream).
    fn drain(&mut self) -> Result<Vec<(i64, RgbFrame)>, VideoError> {
        let mut out = Vec::new();
        self.pictures(&mut out)?;
        Ok(out)
    }

    /// Takes every picture the decoder has ready.
    #[allow(unsafe_code)]
    fn pictures(&mut self, out: &mut Vec<(i64, RgbFrame)>) -> Result<(), VideoError> {
        use rav1d::include::dav1d::headers::DAV1D_PIXEL_LAYOUT_I420;
        use rav1d::include::dav1d::picture::Dav1dPicture;
        use rav1d::src::lib::{dav1d_get_picture, dav1d_picture_unref};
        loop {
            let mut pic = Dav1dPicture::default();
            // SAFETY: the context is open; `pic` is valid to write.
            let r = unsafe { dav1d_get_picture(self.ctx, Some(NonNull::from(&mut pic))) };
            if r.0 == -EAGAIN {
                return Ok(());
            }
            if r.0 != 0 {
                return Err(VideoError::Decode(format!(
                    "dav1d_get_picture: error {}",
                    r.0
                )));
            }
            let conv = (|| {
                let (w, h) = (pic.p.w as usize, pic.p.h as usize);
                if pic.p.bpc != 8 || pic.p.layout != DAV1D_PIXEL_LAYOUT_I420 {
                    return Err(VideoError::Decode(format!(
                        "pictures are {}-bit layout {}: only 8-bit 4:2:0 (yuv420p) is read",
                        pic.p.bpc, pic.p.layout
                    )));
                }
                let (ys, uvs) = (pic.stride[0], pic.stride[1]);
                if ys < w as isize || uvs < w.div_ceil(2) as isize || w == 0 || h == 0 {
                    return Err(VideoError::Decode("picture strides below its width".into()));
                }
                let (ys, uvs) = (ys as usize, uvs as usize);
                let plane = |k: usize, len: usize| -> Result<&[u8], VideoError> {
                    let p = pic.data[k]
                        .ok_or_else(|| VideoError::Decode("a picture plane is missing".into()))?;
                    // SAFETY: dav1d's planes hold `stride × rows` bytes (rows of the plane)
                    // for as long as the picture is referenced (until unref below).
                    Ok(unsafe { std::slice::from_raw_parts(p.as_ptr() as *const u8, len) })
                };
                let ch = h.div_ceil(2);
                let y = plane(0, ys * (h - 1) + w)?;
                let u = plane(1, uvs * (ch - 1) + w.div_ceil(2))?;
                let v = plane(2, uvs * (ch - 1) + w.div_ceil(2))?;
                // the sequence header's colour description (mtrx 1 = BT.709)
                let (bt709, full_range) = match pic.seq_hdr {
                    // SAFETY: the sequence header lives while the picture is referenced.
                    Some(s) => unsafe {
                        let s = s.as_ref();
                        (s.mtrx == 1, s.color_range != 0)
                    },
                    None => (false, false),
                };
                Ok(RgbFrame {
                    height: h,
                    width: w,
                    rgb: yuv420_to_rgb(y, ys, u, v, uvs, w, h, bt709, full_range),
                })
            })();
            let tag = pic.m.timestamp;
            // SAFETY: `pic` was filled by dav1d_get_picture and is released once.
            unsafe { dav1d_picture_unref(Some(NonNull::from(&mut pic))) };
            out.push((tag, conv?));
        }
    }

    /// Drops the decoder's state (before decoding from another sync sample).
    #[allow(unsafe_code)]
    fn flush(&mut self) {
        use rav1d::src::lib::dav1d_flush;
        if let Some(c) = self.ctx {
            // SAFETY: the context is open.
            unsafe { dav1d_flush(c) };
        }
    }
}

impl Drop for Decoder {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        use rav1d::src::lib::dav1d_close;
        if self.ctx.is_some() {
            // SAFETY: the context is open and closed once; dav1d_close sets it to None.
            unsafe { dav1d_close(Some(NonNull::from(&mut self.ctx))) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_and_primaries_convert_as_bt601_limited_range() {
        // Y 16 / 235 are black / white; U = V = 128 is grey
        let y = [16u8, 235, 126, 126];
        let (u, v) = ([128u8], [128u8]);
        let rgb = yuv420_to_rgb(&y, 2, &u, &v, 1, 2, 2, false, false);
        assert_eq!(&rgb[..6], &[0, 0, 0, 255, 255, 255]);
        assert_eq!(&rgb[6..9], &[128, 128, 128]);
        // BT.601 red (Y 81, U 90, V 240) comes back near (255, 0, 0); (Y 234, grey) is 253,
        // as libswscale's pmulhw arithmetic rounds down (the exact value is 253.8)
        let rgb = yuv420_to_rgb(&[234; 4], 2, &[128], &[128], 1, 2, 2, false, false);
        assert_eq!(&rgb[..3], &[253, 253, 253]);
        let rgb = yuv420_to_rgb(&[81; 4], 2, &[90], &[240], 1, 2, 2, false, false);
        assert!(
            rgb[0] >= 253 && rgb[1] <= 2 && rgb[2] <= 2,
            "{:?}",
            &rgb[..3]
        );
    }

    #[test]
    fn garbage_and_truncated_files_are_errors() {
        assert!(matches!(parse_mp4(b""), Err(VideoError::Container(_))));
        assert!(matches!(
            parse_mp4(&[0, 0, 0, 9, b'm', b'o', b'o', b'v']),
            Err(VideoError::Container(_))
        ));
        // a box whose size runs past the end
        let mut b = vec![0, 0, 1, 0];
        b.extend_from_slice(b"moov");
        assert!(parse_mp4(&b).is_err());
        // size 1 with a 64-bit size below the header
        let mut b = vec![0, 0, 0, 1];
        b.extend_from_slice(b"moov");
        b.extend_from_slice(&4u64.to_be_bytes());
        assert!(parse_mp4(&b).is_err());
    }
}
