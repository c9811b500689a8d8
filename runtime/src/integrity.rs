//! Integrity in flight: the blob's bytes re-checked while the policy runs, a bounded number of
//! bytes per control step, so that a bit that flips in the flash or RAM the weights are read
//! from is noticed within one re-check cycle.
//!
//! The runtime reads every weight in place from the blob ([`crate::Policy`] borrows it), so
//! checking the blob's bytes checks the weights the kernels read. [`Scrubber::new`] splits the
//! signed part of the blob (preamble, header, weights and CRC: everything but the signature
//! section) into segments of `segment_bytes`, computes each segment's CRC-32 into a table the
//! caller provides (4 bytes per segment, e.g. a `static` or a stack array: no heap) and, in the
//! same pass, the CRC of the whole, which must equal the CRC stored in the blob: the table is
//! built from bytes that are the ones `wrist convert` wrote. Each [`Scrubber::tick`] then
//! re-checks one segment, in order, cycling; a segment whose CRC changed is
//! [`Error::WeightsCorrupted`] with its byte range. A full cycle is [`Scrubber::segments`]
//! ticks (`wrist plan --scrub-bytes` prints it for a blob and a control period), so a flip
//! anywhere is detected at most that many ticks after it happened.
//!
//! CRC-32 detects every 1- and 2-bit error and every burst of up to 32 bits in a segment
//! (which is what a flipped cell or a failed word is); it is a checksum against faults, not a
//! defence against an attacker with write access to the memory (the signature covers that at
//! load time).
//!
//! What is not covered: the header values [`crate::Policy`] decoded at load into its own
//! struct (normalisation statistics, DDIM schedule) and the arena. The guard
//! ([`crate::guard`]) bounds what any such fault can do to the arm: every action it passes is
//! finite and inside the blob's action bounds.
#![forbid(unsafe_code)]

use crate::blob::framing;
use crate::crc::{crc32, Crc32};
use crate::error::Error;

/// Table entries [`Scrubber::new`] needs for a blob of `signed_len` bytes (up to and including
/// its CRC: `Blob::total_len`) in segments of `segment_bytes` (0 when `segment_bytes` is 0).
pub const fn table_len(signed_len: usize, segment_bytes: usize) -> usize {
    if segment_bytes == 0 {
        0
    } else {
        signed_len.div_ceil(segment_bytes)
    }
}

/// Where a [`Scrubber::tick`] got to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScrubStep {
    /// The segment checked in this tick.
    pub segment: usize,
    /// Whether this tick checked the last segment (a full cycle ended).
    pub cycle_done: bool,
    /// Full cycles completed so far.
    pub cycles: u64,
}

/// The incremental re-check of one blob: see the module docs. It holds the segment table and
/// its cursor, not the blob: each call is given the bytes to check (the ones the policy reads:
/// the same slice `Policy::new` was given).
#[derive(Debug)]
pub struct Scrubber<'t> {
    signed_len: usize,
    segment: usize,
    table: &'t mut [u32],
    next: usize,
    cycles: u64,
}

impl<'t> Scrubber<'t> {
    /// Builds the segment table of `blob` (the whole blob as loaded, signed or not) for
    /// segments of `segment_bytes` (≥ 1; a multiple of 8 is fastest) in `table`, which must
    /// hold at least [`table_len`] entries. `InvalidField` for a zero segment size, `InputSize`
    /// for a short table, the framing's error for bytes that are not a blob, and `Checksum`
    /// when the bytes no longer match their stored CRC.
    pub fn new(blob: &[u8], segment_bytes: usize, table: &'t mut [u32]) -> Result<Self, Error> {
        if segment_bytes == 0 {
            return Err(Error::InvalidField {
                field: "segment_bytes",
                reason: "must be at least 1",
            });
        }
        let fr = framing(blob)?;
        let bytes = &blob[..fr.signed_len];
        let n = table_len(bytes.len(), segment_bytes);
        if table.len() < n {
            return Err(Error::InputSize {
                what: "scrub table",
                expected: n.min(u32::MAX as usize) as u32,
                got: table.len().min(u32::MAX as usize) as u32,
            });
        }
        let body = bytes.len() - 4;
        let mut whole = Crc32::new();
        for (i, seg) in bytes.chunks(segment_bytes).enumerate() {
            let start = i * segment_bytes;
            // the whole-blob CRC covers every byte before the stored CRC
            if start < body {
                whole.update(&seg[..seg.len().min(body - start)]);
            }
            table[i] = crc32(seg);
        }
        let stored = u32::from_le_bytes([
            bytes[body],
            bytes[body + 1],
            bytes[body + 2],
            bytes[body + 3],
        ]);
        let computed = whole.finish();
        if stored != computed {
            return Err(Error::Checksum { stored, computed });
        }
        Ok(Scrubber {
            signed_len: bytes.len(),
            segment: segment_bytes,
            table: &mut table[..n],
            next: 0,
            cycles: 0,
        })
    }

    /// Segments, i.e. ticks per full cycle.
    pub fn segments(&self) -> usize {
        self.table.len()
    }

    /// Bytes re-checked per tick (the last segment may be shorter).
    pub fn segment_bytes(&self) -> usize {
        self.segment
    }

    /// Full cycles completed.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Bytes of the blob the table covers (up to and including its CRC).
    pub fn signed_len(&self) -> usize {
        self.signed_len
    }

    /// Re-checks the next segment of `blob` (the bytes [`Scrubber::new`] was given, as they are
    /// now). [`Error::WeightsCorrupted`] when the segment's bytes changed since then (or `blob`
    /// is shorter than the table covers); the cursor still advances, so the following ticks
    /// check the rest (a caller that keeps running after the first fault finds every changed
    /// segment).
    pub fn tick(&mut self, blob: &[u8]) -> Result<ScrubStep, Error> {
        let i = self.next;
        let start = i * self.segment;
        let end = (start + self.segment).min(self.signed_len);
        let crc = crc32(blob.get(start..end).unwrap_or(&[]));
        self.next += 1;
        let cycle_done = self.next == self.table.len();
        if cycle_done {
            self.next = 0;
            self.cycles += 1;
        }
        if blob.len() < end || crc != self.table[i] {
            return Err(Error::WeightsCorrupted {
                offset: start as u64,
                len: (end - start) as u32,
            });
        }
        Ok(ScrubStep {
            segment: i,
            cycle_done,
            cycles: self.cycles,
        })
    }

    /// Re-checks every segment now (at start-up, or before resuming after a fault); the first
    /// changed segment is the error. The cursor is where it was.
    pub fn check_all(&self, blob: &[u8]) -> Result<(), Error> {
        if blob.len() < self.signed_len {
            return Err(Error::WeightsCorrupted {
                offset: 0,
                len: self.signed_len.min(u32::MAX as usize) as u32,
            });
        }
        for (i, seg) in blob[..self.signed_len].chunks(self.segment).enumerate() {
            if crc32(seg) != self.table[i] {
                return Err(Error::WeightsCorrupted {
                    offset: (i * self.segment) as u64,
                    len: seg.len() as u32,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_len_rounds_up() {
        assert_eq!(table_len(100, 10), 10);
        assert_eq!(table_len(101, 10), 11);
        assert_eq!(table_len(5, 10), 1);
        assert_eq!(table_len(5, 0), 0);
    }

    #[test]
    fn refuses_bad_arguments() {
        let mut t = [0u32; 4];
        assert!(matches!(
            Scrubber::new(&[0u8; 64], 0, &mut t),
            Err(Error::InvalidField { .. })
        ));
        assert_eq!(
            Scrubber::new(
                b"not a blob, not a blob, not a blob, not a blob",
                16,
                &mut t
            )
            .unwrap_err(),
            Error::BadMagic
        );
    }
}
