//! AV1 decoding with rav1d (through its dav1d C API): the frames nearest to requested
//! timestamps, decoded from the sync sample before each, as RGB24.

use super::error::{bad, VideoError};
use super::mp4::Track;
use super::rgb::{yuv420_to_rgb, RgbFrame};
use std::ffi::c_int;
use std::ptr::NonNull;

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
