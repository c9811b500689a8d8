//! The fixed sizes and alignments of the C API (`WRIST_MAX_CAMERAS`, `WRIST_BLOB_ALIGN`, …),
//! checked at compile time against the runtime's values.

use core::mem::size_of;

use wrist_runtime::config::{MAX_CAMERAS, MAX_OBS_STEPS};

/// Most cameras a model has (frames per observation).
pub const WRIST_MAX_CAMERAS: usize = 4;
/// Most observation steps a model has (observations per `wrist_predict_chunk` window).
pub const WRIST_MAX_OBS_STEPS: usize = 8;
/// Alignment the blob must have, in bytes.
pub const WRIST_BLOB_ALIGN: usize = 4;
/// Alignment the arena must have, in bytes.
pub const WRIST_ARENA_ALIGN: usize = 4;
/// Bytes of an Ed25519 public key (`wrist_policy_init_trusted`'s keys).
pub const WRIST_KEY_LEN: usize = 32;
/// Bytes of a policy identity (`wrist_policy_init_trusted`'s `policy_id`).
pub const WRIST_POLICY_ID_LEN: usize = 16;

// The header's constants are literals (cbindgen does not evaluate paths): the runtime's values.
const _: () = {
    assert!(WRIST_MAX_CAMERAS == MAX_CAMERAS);
    assert!(WRIST_MAX_OBS_STEPS == MAX_OBS_STEPS);
    assert!(WRIST_BLOB_ALIGN == wrist_runtime::blob::BLOB_ALIGN);
    assert!(WRIST_POLICY_ID_LEN == wrist_runtime::signature::POLICY_ID_LEN);
    assert!(WRIST_KEY_LEN == size_of::<wrist_runtime::signature::PublicKey>());
};
