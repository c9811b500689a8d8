//! `wrist keygen`: an Ed25519 key pair for signing blobs.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct KeygenArgs {
    /// Path prefix of the two files.
    #[arg(short, long)]
    out: PathBuf,
}

pub fn run(args: KeygenArgs) -> Result<()> {
    let KeygenArgs { out } = args;
    let k = wrist_convert::sign::SigningKey::generate()?;
    let (sec, public) = wrist_convert::sign::write_key_pair(&k, &out)?;
    println!("secret key  {sec} (keep it off the robot; mode 0600)");
    println!("public key  {public}");
    println!("key         {}", wrist_convert::sign::hex(&k.public()));
    println!("to trust it in a firmware, embed the .pub file or this constant:");
    print!("{}", wrist_convert::sign::rust_const(&k.public()));
    Ok(())
}
