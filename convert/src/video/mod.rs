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
//!
//! ## Why the demuxer is not `mp4parse`
//!
//! Mozilla's `mp4parse` (0.17.0, Firefox's MP4 parser) reads LeRobot's files as this demuxer
//! does: on the four fixture videos (`tests/fixtures/video-dataset*/`, LeRobot 0.6.1 and
//! 0.7.1) its sample table, shifted by the edit's media time, has the same offsets, sizes,
//! presentation times and sync flags for all 18 samples, and its `av1C` record the same
//! configuration OBUs, with the same 96×96 size and 10240 timescale. wrist does not use it:
//! - its sample table (`create_sample_table`) is behind the `unstable-api` feature, without a
//!   stability promise;
//! - it does not name the codec it refuses: an `avc1` entry holding an `av1C` (the test
//!   `bad_video_input_gives_typed_errors`) is `StsdBadVideoSampleEntry`, and HEVC has no
//!   `CodecType`, so [`VideoError::Codec`] would still need this module's `stsd` walk;
//! - it reads files this demuxer refuses: an `stts` covering fewer samples than `stsz` (the
//!   rest repeat the last decode time, so a timestamp picks the wrong frame), and a file cut
//!   after `moov`, before any coded data (14 of the 7,512 truncations of a fixture file; none
//!   is read only here). It refuses others for boxes this demuxer does not need (`mvhd`,
//!   `tkhd` versions): of 2,604 single-byte flips of a fixture's `moov`, 49 are read only here,
//!   14 only by `mp4parse`, and none is read differently by the two;
//! - it adds five crates to the build (`mp4parse`, `bitreader`, `fallible_collections`,
//!   `static_assertions`, a third `hashbrown`; about 13 s of release build on two cores),
//!   6,900 lines of parser, most of them for AVIF, and the first MPL-2.0 code linked into
//!   `wrist`.
//!
//! Neither reads fragmented MP4 (`moof`), which LeRobot does not write. Both take one edit:
//! this demuxer the first entry's media time, `mp4parse` the entry after a leading empty edit.

mod decode;
mod error;
mod mp4;
mod rgb;

pub use decode::decode_frames;
pub use error::VideoError;
pub use mp4::{parse_mp4, Sample, Track};
pub use rgb::{yuv420_to_rgb, RgbFrame};
