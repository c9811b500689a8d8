//! `firmware-sim`: the Push-T device loop (the main job) and the simulator's golden checks.
//!
//! `firmware-sim` (no arguments) runs Push-T episodes with the default policy, an UNTRAINED
//! Push-T-shaped policy built from the deterministic weight generator on first run, and prints
//! the summary. `firmware-sim check-golden <dir>` checks the simulator against gym-pusht data.
//!
//! The subcommands live in [`cli`], one module each; this file holds the command line's shape and
//! dispatches.

mod cli;

use clap::{Parser, Subcommand};
use cli::common::report;
use cli::{compare_blobs::CompareBlobsArgs, run::RunArgs, soak::SoakArgs};
use firmware_sim::device;
use std::path::PathBuf;
use std::process::ExitCode;

#[global_allocator]
static ALLOC: device::CountingAlloc = device::CountingAlloc;

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "Push-T device loop for wrist policies, and gym-pusht golden checks"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run episodes with a policy (or the scripted mover) under a control deadline (the default).
    Run(RunArgs),
    /// Neural-collapse metrics (CDNV, STDNorm, STDAngle) of a blob's encoder features over RePo classes.
    NcReport(firmware_sim::nc_report::NcReportArgs),
    /// Run the MPC expert for N seeded episodes; print success rate, coverage and decision time.
    Expert(firmware_sim::expert::ExpertArgs),
    /// Record expert demonstrations as a LeRobot v3.0 dataset (parquet, PNG image features).
    Record(firmware_sim::dataset::RecordArgs),
    /// DAgger: a policy acts, the expert (demonstration mode) labels every state it visits; a
    /// LeRobot v3.0 dataset with the layout of `record --env-state`.
    Dagger(firmware_sim::dagger::DaggerArgs),
    /// Closed loop with two blobs of the same policy on the same seeds: per seed, the first step
    /// at which the block positions differ by more than --tol-px, and the final coverages.
    CompareBlobs(CompareBlobsArgs),
    /// The device loop over many episodes in one process (default 1,000 = 300,000 control
    /// ticks): heap allocations, arena guard, blob hash, memory growth, latency drift, digest.
    Soak(SoakArgs),
    /// Check the simulator against a folder in the gym-pusht golden format.
    CheckGolden {
        /// The folder.
        dir: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        Some(Cmd::CheckGolden { dir }) => cli::check_golden::run(&dir),
        Some(Cmd::Run(a)) => report(cli::run::run(a)),
        Some(Cmd::CompareBlobs(a)) => report(cli::compare_blobs::run(a)),
        Some(Cmd::Soak(a)) => report(cli::soak::run(a)),
        Some(Cmd::NcReport(a)) => report(firmware_sim::nc_report::run_cli(&a)),
        Some(Cmd::Expert(a)) => report(firmware_sim::expert::run_cli(&a)),
        Some(Cmd::Record(a)) => report(firmware_sim::dataset::run_cli(&a)),
        Some(Cmd::Dagger(a)) => report(firmware_sim::dagger::run_cli(&a)),
        None => report(cli::run::run(cli.run)),
    }
}
