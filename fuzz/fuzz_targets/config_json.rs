//! The converter's config.json parsing on fuzzed text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(c) = wrist_convert::lerobot::parse_config(text) {
            // Whatever it accepts, the runtime's validation accepts too, and the tensor list builds.
            assert!(c.model.validate().is_ok());
            let _ = wrist_convert::write::tensor_list(&c.model, 1);
            let _ = wrist_runtime::arena::plan(&c.model);
        }
    }
});
