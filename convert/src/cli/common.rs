//! Helpers more than one subcommand uses.

use anyhow::{Context, Result};
use std::path::Path;
use wrist_convert::AlignedBytes;

/// Reads a file (a blob) into 64-byte-aligned memory; the error names the file.
pub fn load(path: &Path) -> Result<AlignedBytes> {
    AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))
}
