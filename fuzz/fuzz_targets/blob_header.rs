//! Blob header + tensor-table validation and tensor binding on fuzzed header bytes (the checks
//! `Blob::parse` makes after the CRC), against a real weight section.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wrist_runtime::blob::Blob;
use wrist_runtime::policy::bind_model;
use wrist_runtime::weights::BlobSource;

fuzz_target!(|data: &[u8]| {
    let weights = wrist_fuzz::weights_of(wrist_fuzz::real_blob());
    if let Ok(blob) = Blob::from_sections(data, weights) {
        let mut src = BlobSource::new(&blob);
        if bind_model(
            &mut src,
            &blob.header.model,
            blob.header.schedule.steps.len(),
        )
        .is_ok()
        {
            let _ = src.finish();
        }
    }
});
