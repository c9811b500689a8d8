//! The MP4 demuxer and the AV1 decoding of LeRobot video datasets (`wrist_convert::video`) on
//! fuzzed files: typed errors, never a panic or an abort (seeds: the LeRobot-written fixture
//! videos).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(t) = wrist_convert::video::parse_mp4(data) {
        if t.samples.len() <= 64 && (t.width as u64) * (t.height as u64) <= 1 << 20 {
            let times: Vec<f64> = (0..t.samples.len().min(4)).map(|i| t.time_s(i)).collect();
            let _ = wrist_convert::video::decode_frames(data, &t, &times, 1e-4);
        }
    }
});
