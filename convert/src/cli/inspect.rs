//! `wrist inspect`: a blob's config, tensors by stage, arena bytes and MACs; with `--trust`,
//! the signature check a device would make (exit 1 unless it passes).

use super::common::load;
use anyhow::{anyhow, Result};
use std::path::PathBuf;
use wrist_convert::inspect;
use wrist_runtime::blob::Blob;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The blob.
    blob: PathBuf,
    /// Public key files to check the signature against (exit non-zero unless the blob is
    /// signed by one of them and verifies).
    #[arg(long, value_delimiter = ',')]
    trust: Vec<PathBuf>,
    /// With `--trust`: public key files of revoked keys (refused even when trusted).
    #[arg(long, value_delimiter = ',', requires = "trust")]
    revoked: Vec<PathBuf>,
    /// With `--trust`: the device's minimum security counter (older blobs are refused).
    #[arg(long, default_value_t = 0, requires = "trust")]
    min_counter: u32,
    /// With `--trust`: the policy identity the device expects.
    #[arg(long, requires = "trust")]
    policy_id: Option<String>,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let InspectArgs {
        blob,
        trust,
        revoked,
        min_counter,
        policy_id,
    } = args;
    let bytes = load(&blob)?;
    let b = Blob::parse(bytes.as_slice()).map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    print!("{}", inspect::report(&b));
    println!("{}", inspect::signature_line(&b, bytes.as_slice()));
    if !trust.is_empty() {
        let keys = trust
            .iter()
            .map(|p| wrist_convert::sign::read_public_key(p))
            .collect::<Result<Vec<_>, _>>()?;
        let revoked = revoked
            .iter()
            .map(|p| wrist_convert::sign::read_public_key(p))
            .collect::<Result<Vec<_>, _>>()?;
        let mut t = wrist_runtime::blob::Trust::keys(&keys)
            .revoked(&revoked)
            .min_counter(min_counter);
        if let Some(n) = &policy_id {
            t = t.policy(
                wrist_runtime::signature::policy_id(n)
                    .ok_or_else(|| anyhow!("--policy-id {n:?}: 1 to 16 bytes, no NUL"))?,
            );
        }
        match wrist_runtime::blob::verify_trusted(bytes.as_slice(), &t) {
            Ok(sec) => println!(
                "trusted     yes: signed by {}, every byte verifies, counter {} ≥ minimum {}",
                wrist_convert::sign::hex(&sec.signer),
                sec.security_counter,
                min_counter
            ),
            Err(e) => {
                println!("trusted     NO: {e}");
                std::process::exit(1);
            }
        }
    }
    Ok(())
}
