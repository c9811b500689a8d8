//! The ISO BMFF (MP4) demuxer: the first video track's sample table (offsets, sizes,
//! presentation times, sync samples), its size and timescale, and the `av1C` configuration
//! OBUs, every read bounds-checked.

use super::error::{bad, VideoError};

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

#[cfg(test)]
mod tests {
    use super::*;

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
