//! Helpers more than one subcommand uses.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use wrist_convert::AlignedBytes;

/// Reads a file (a blob) into 64-byte-aligned memory; the error names the file.
pub fn load(path: &Path) -> Result<AlignedBytes> {
    AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))
}

/// The trust options of `inspect` and `export-lerobot`: what a device would require of the blob.
#[derive(clap::Args)]
pub struct TrustArgs {
    /// Public key files: the blob must be signed by one of them and verify.
    #[arg(long, value_delimiter = ',')]
    pub trust: Vec<PathBuf>,
    /// With `--trust`: public key files of revoked keys (refused even when trusted).
    #[arg(long, value_delimiter = ',', requires = "trust")]
    pub revoked: Vec<PathBuf>,
    /// With `--trust`: the minimum security counter (older blobs are refused).
    #[arg(long, default_value_t = 0, requires = "trust")]
    pub min_counter: u32,
    /// With `--trust`: the policy identity the signature must carry.
    #[arg(long, requires = "trust")]
    pub policy_id: Option<String>,
}
