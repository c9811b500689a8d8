//! `wrist export-lerobot`: a LeRobot policy folder that runs a blob through the
//! `lerobot_policy_wrist` plugin (`lerobot-eval --policy.path=<folder>`).
//!
//! The folder holds `config.json` (policy type `wrist`: the blob's features, observation steps,
//! horizon and action steps, the trust to load it with) and a copy of the blob, plus the public
//! keys the config names. The blob carries its normalisation, so the plugin's processors apply
//! none; no weights file is written.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Map, Value};
use wrist_runtime::blob::{verify_trusted, Blob};

/// Where each chunk's initial noise comes from in the plugin (`config.noise`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseSource {
    /// torch's global generator, drawn as LeRobot's diffusion policy draws it.
    Torch,
    /// The runtime's own seeded generator.
    Wrist,
}

/// What goes into the folder besides the blob.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Public key files the plugin must verify the blob against (copied into the folder).
    pub trust: Vec<PathBuf>,
    /// Revoked public key files (copied into the folder).
    pub revoked: Vec<PathBuf>,
    /// The minimum security counter.
    pub min_counter: u32,
    /// The policy identity the signature must carry.
    pub policy_id: Option<String>,
    /// The noise source.
    pub noise: NoiseSource,
    /// The runtime generator's seed (with [`NoiseSource::Wrist`]).
    pub seed: u64,
    /// Kernel threads.
    pub threads: usize,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            trust: Vec::new(),
            revoked: Vec::new(),
            min_counter: 0,
            policy_id: None,
            noise: NoiseSource::Torch,
            seed: 0,
            threads: 1,
        }
    }
}

/// The blob file's name inside the folder.
pub const BLOB_NAME: &str = "policy.blob";

/// The `config.json` of a wrist policy folder for `blob` (validated first).
pub fn lerobot_config(
    blob: &[u8],
    source: &str,
    o: &ExportOptions,
    keys: &[String],
    revoked: &[String],
) -> Result<Value> {
    let b = Blob::parse(blob).map_err(|e| anyhow!("{source}: {e}"))?;
    let m = &b.header.model;
    let mut inputs = Map::new();
    for key in b.header.cameras.iter() {
        inputs.insert(
            key.to_string(),
            json!({"type": "VISUAL", "shape": [3, m.image.height, m.image.width]}),
        );
    }
    if m.env_state_dim > 0 {
        inputs.insert(
            "observation.environment_state".into(),
            json!({"type": "ENV", "shape": [m.env_state_dim]}),
        );
    }
    inputs.insert(
        "observation.state".into(),
        json!({"type": "STATE", "shape": [m.state_dim]}),
    );
    Ok(json!({
        "type": "wrist",
        "blob": BLOB_NAME,
        "trusted_keys": keys,
        "revoked_keys": revoked,
        "min_counter": o.min_counter,
        "policy_id": o.policy_id,
        "noise": match o.noise { NoiseSource::Torch => "torch", NoiseSource::Wrist => "wrist" },
        "seed": o.seed,
        "threads": o.threads,
        "n_obs_steps": m.n_obs_steps,
        "horizon": m.horizon,
        "n_action_steps": m.n_action_steps,
        "input_features": inputs,
        "output_features": {"action": {"type": "ACTION", "shape": [m.action_dim]}},
        "device": "cpu",
        "use_amp": false,
        "push_to_hub": false,
        "source": source,
    }))
}

fn file_name(p: &Path) -> Result<String> {
    p.file_name()
        .and_then(|n| n.to_str())
        .map(str::to_string)
        .ok_or_else(|| anyhow!("{}: not a file name", p.display()))
}

/// Writes the folder `dir` for the blob at `blob_path`; with trust options, the blob must pass
/// them now (as the plugin will check when it loads). Returns the config written.
pub fn export_lerobot(blob_path: &Path, dir: &Path, o: &ExportOptions) -> Result<Value> {
    let bytes = crate::AlignedBytes::read(blob_path)
        .with_context(|| format!("reading {}", blob_path.display()))?;
    let source = blob_path.display().to_string();
    if o.trust.is_empty() && (!o.revoked.is_empty() || o.min_counter > 0 || o.policy_id.is_some()) {
        bail!("--revoked, --min-counter and --policy-id need --trust");
    }
    if !o.trust.is_empty() {
        let t = crate::sign::TrustFiles::read(
            &o.trust,
            &o.revoked,
            o.min_counter,
            o.policy_id.as_deref(),
        )?;
        verify_trusted(bytes.as_slice(), &t.trust())
            .map_err(|e| anyhow!("{source}: refused by the trust given: {e}"))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let names = |paths: &[PathBuf], prefix: &str| -> Result<Vec<String>> {
        let mut out = Vec::new();
        for (i, p) in paths.iter().enumerate() {
            let name = format!("{prefix}{i}-{}", file_name(p)?);
            std::fs::copy(p, dir.join(&name))
                .with_context(|| format!("copying {} into {}", p.display(), dir.display()))?;
            out.push(name);
        }
        Ok(out)
    };
    let keys = names(&o.trust, "trusted-")?;
    let revoked = names(&o.revoked, "revoked-")?;
    let config = lerobot_config(bytes.as_slice(), &source, o, &keys, &revoked)?;
    std::fs::write(dir.join(BLOB_NAME), bytes.as_slice())
        .with_context(|| format!("writing {}", dir.join(BLOB_NAME).display()))?;
    let text = serde_json::to_string_pretty(&config)? + "\n";
    std::fs::write(dir.join("config.json"), text)
        .with_context(|| format!("writing {}", dir.join("config.json").display()))?;
    Ok(config)
}
