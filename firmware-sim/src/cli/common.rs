//! What the subcommands share: the device loop with a progress bar over its episodes, loading
//! and checking a blob, and the exit code of a result.

use anyhow::{Context, Result};
use firmware_sim::device::{self, Driver, LoopConfig};
use indicatif::ProgressBar;
use std::path::Path;
use std::process::ExitCode;
use wrist_convert::{AlignedBytes, Progress};
use wrist_runtime::{Policy, Schedule};

/// A progress bar over `n` episodes of the device loop (on stderr when it is a terminal; only
/// for more than one episode). It advances between episodes, never inside a control step.
pub fn episodes_bar(n: usize, what: &str) -> ProgressBar {
    if n > 1 {
        Progress::Terminal.bar(n as u64, what)
    } else {
        ProgressBar::hidden()
    }
}

/// The device loop with a progress bar over its episodes ([`episodes_bar`]).
pub fn run_loop(driver: Driver<'_, '_>, cfg: &LoopConfig, what: &str) -> Result<device::Summary> {
    run_loop_faults(driver, cfg, &device::FaultSetup::default(), what)
}

/// [`run_loop`] with faults injected.
pub fn run_loop_faults(
    driver: Driver<'_, '_>,
    cfg: &LoopConfig,
    setup: &device::FaultSetup,
    what: &str,
) -> Result<device::Summary> {
    let bar = episodes_bar(cfg.episodes, what);
    let s = device::run_on_faults(&mut device::Rig::new(), driver, cfg, setup, &bar);
    bar.finish_and_clear();
    Ok(s?)
}

/// Refuses (naming `path` and the mismatch) a blob that does not parse or whose policy does not
/// fit the simulator ([`device::check_policy_fits`]).
pub fn check_fits(path: &Path, bytes: &AlignedBytes) -> Result<()> {
    let parsed = wrist_runtime::blob::Blob::parse(bytes.as_slice())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    device::check_policy_fits(&parsed.header.model)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The blob at `path` and a zeroed arena of the size `schedule` needs.
pub fn load_blob(path: &Path, schedule: &Schedule) -> Result<(AlignedBytes, AlignedBytes)> {
    let bytes = AlignedBytes::read(path).with_context(|| format!("reading {}", path.display()))?;
    check_fits(path, &bytes)?;
    let need = Policy::arena_bytes_for(bytes.as_slice(), schedule)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok((bytes, AlignedBytes::zeroed(need)))
}

/// The exit code of a subcommand's result (printing the error).
pub fn report(r: Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
