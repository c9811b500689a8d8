//! The errors of reading a video: container, codec, decoding, timestamp.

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

pub(super) fn bad(why: impl Into<String>) -> VideoError {
    VideoError::Container(why.into())
}
