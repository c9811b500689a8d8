//! The converter's safetensors reading (checkpoint and processor files) and the skeleton
//! materialiser on fuzzed bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(t) =
        wrist_convert::lerobot::Tensors::from_bytes(Path::new("fuzz.safetensors"), data.to_vec())
    {
        for n in t.names() {
            let _ = t.get(&n);
            let _ = t.require_shape(&n, &[2]);
        }
    }
    // At most 1 MB of generated data per input (the limit is the point of the API).
    let _ = wrist_convert::wgen::materialize_with_limit(data, 1, 1 << 20);
});
