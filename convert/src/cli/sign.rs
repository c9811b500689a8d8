//! `wrist sign`: sign a blob (replacing a signature it may carry).

use anyhow::{anyhow, Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SignArgs {
    /// The blob.
    blob: PathBuf,
    /// Secret key file from `wrist keygen`.
    #[arg(long)]
    key: PathBuf,
    /// The security counter signed into the blob (anti-rollback: devices refuse blobs whose
    /// counter is below the minimum they store; raise it with every release that must
    /// replace the previous one).
    #[arg(long)]
    counter: u32,
    /// The policy identity signed into the blob (1 to 16 bytes, e.g. `pusht-state`;
    /// devices that expect one refuse other policies).
    #[arg(long)]
    policy_id: Option<String>,
    /// Where to write the signed blob (default: in place).
    #[arg(short, long)]
    out: Option<PathBuf>,
}

pub fn run(args: SignArgs) -> Result<()> {
    let SignArgs {
        blob,
        key,
        counter,
        policy_id,
        out,
    } = args;
    let k = wrist_convert::sign::SigningKey::read(&key)?;
    let meta = wrist_convert::sign::SignMeta::new(counter, policy_id.as_deref())?;
    let bytes = std::fs::read(&blob).with_context(|| format!("reading {}", blob.display()))?;
    let signed = wrist_convert::sign::sign_blob(&bytes, &k, &meta)
        .map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    let out = out.unwrap_or(blob);
    std::fs::write(&out, &signed).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "signed {} ({} bytes) with key {}, security counter {}{}",
        out.display(),
        signed.len(),
        wrist_convert::sign::hex(&k.public()),
        counter,
        policy_id
            .map(|p| format!(", policy id {p:?}"))
            .unwrap_or_default()
    );
    Ok(())
}
