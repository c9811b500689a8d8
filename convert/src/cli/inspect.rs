//! `wrist inspect`: a blob's config, tensors by stage, arena bytes and MACs; with `--trust`,
//! the signature check a device would make (exit 1 unless it passes).

use super::common::{load, TrustArgs};
use anyhow::{anyhow, Result};
use std::path::PathBuf;
use wrist_convert::inspect;
use wrist_runtime::blob::Blob;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The blob.
    blob: PathBuf,
    #[command(flatten)]
    trust: TrustArgs,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let InspectArgs {
        blob,
        trust:
            TrustArgs {
                trust,
                revoked,
                min_counter,
                policy_id,
            },
    } = args;
    let bytes = load(&blob)?;
    let b = Blob::parse(bytes.as_slice()).map_err(|e| anyhow!("{}: {e}", blob.display()))?;
    print!("{}", inspect::report(&b));
    println!("{}", inspect::signature_line(&b, bytes.as_slice()));
    if !trust.is_empty() {
        let t = wrist_convert::sign::TrustFiles::read(
            &trust,
            &revoked,
            min_counter,
            policy_id.as_deref(),
        )?;
        match wrist_runtime::blob::verify_trusted(bytes.as_slice(), &t.trust()) {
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
