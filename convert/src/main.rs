//! `wrist`: convert LeRobot diffusion checkpoints to blobs, inspect them, run them.
//! With no subcommand it runs `demo`: an untrained policy through `select_action` on synthetic frames.
//!
//! The subcommands live in [`cli`], one module each (`cli/<name>.rs`: its arguments and its
//! `run`); this file holds the command line's shape and dispatches.

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};
use cli::{
    convert::ConvertArgs, demo::DemoArgs, export_lerobot::ExportLerobotArgs, inspect::InspectArgs,
    keygen::KeygenArgs, plan::PlanArgs, run::RunArgs, sign::SignArgs, synth::SynthArgs,
    verify::VerifyArgs,
};

#[derive(Parser)]
#[command(
    name = "wrist",
    version,
    about = "Deploy LeRobot diffusion policies with a no_std, heap-free runtime"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Convert a LeRobot pretrained_model folder into a blob.
    Convert(ConvertArgs),
    /// Make an Ed25519 key pair for signing blobs: OUT.key (secret, mode 0600) and OUT.pub
    /// (the public key a firmware embeds).
    Keygen(KeygenArgs),
    /// Sign a blob (replacing a signature it may carry).
    Sign(SignArgs),
    /// Compare a (quantised) blob with the f32 path: per-layer SQNR, features, chunk and action
    /// errors on a rollout; exits non-zero outside the bounds.
    Verify(VerifyArgs),
    /// Show a blob's config, tensors by stage, arena bytes and MACs.
    Inspect(InspectArgs),
    /// The budget planner: for a control period, the chunk-ahead work per control step, the
    /// threshold and the slowest step that fit, from the blob's per-op costs measured on this
    /// machine (or read from a cost file measured on the target); exits 1 when none fits.
    Plan(PlanArgs),
    /// Run the golden closed rollout on io.safetensors inputs and write the outputs.
    Run(RunArgs),
    /// Write an untrained LeRobot-format Push-T checkpoint (deterministic generator weights).
    Synth(SynthArgs),
    /// Write a LeRobot policy folder that runs the blob through the `lerobot_policy_wrist`
    /// plugin: `lerobot-eval --policy.path=DIR` (config.json of policy type `wrist` and a copy
    /// of the blob; the plugin applies no normalisation, the blob carries it).
    ExportLerobot(ExportLerobotArgs),
    /// Build the default untrained Push-T policy and print the actions it takes (the default).
    Demo(DemoArgs),
}

fn main() -> Result<()> {
    match Cli::parse().cmd.unwrap_or(Cmd::Demo(DemoArgs {
        steps: 16,
        down_dims: vec![64, 128, 256],
        seed: 1,
    })) {
        Cmd::Convert(a) => cli::convert::run(a),
        Cmd::Keygen(a) => cli::keygen::run(a),
        Cmd::Sign(a) => cli::sign::run(a),
        Cmd::Verify(a) => cli::verify::run(a),
        Cmd::Inspect(a) => cli::inspect::run(a),
        Cmd::Plan(a) => cli::plan::run(a),
        Cmd::Run(a) => cli::run::run(a),
        Cmd::Synth(a) => cli::synth::run(a),
        Cmd::ExportLerobot(a) => cli::export_lerobot::run(a),
        Cmd::Demo(a) => cli::demo::run(a),
    }
}
