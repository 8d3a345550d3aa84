//! The `curbfuse` binary: a thin shell over `curbfuse_cli`.
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use curbfuse_cli::commands;

/// Training allocates and frees tensors of tens of MiB every step; glibc's malloc returns them
/// to the kernel each time (mmap/munmap and page faults took a quarter of a step's time), while
/// mimalloc keeps them for reuse. Device builds (no `train`) keep the system allocator.
#[cfg(feature = "train")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Curb detection for a pedestrian walker (camera + Leddar M16).
#[derive(Debug, Parser)]
#[command(name = "curbfuse", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write a simulated walker-dataset v1 directory.
    Simulate(commands::simulate::Args),
    /// Validate a dataset and print its counts.
    Check(commands::check::Args),
    /// Train a model (FusionNet or a single branch).
    #[cfg(feature = "train")]
    Train(commands::train::Args),
    /// Evaluate a model (burn weights or .onnx) on a dataset.
    Val(commands::val::Args),
    /// Export burn weights to ONNX.
    #[cfg(feature = "train")]
    Export(commands::export::Args),
    /// Predict frames with an exported .onnx model (tract).
    Predict(commands::predict::Args),
    /// iGPR curb features of every Leddar frame.
    Features(commands::features::Args),
    /// Train camera-only, Leddar-only, fusion (and the iGPR baseline) on one split.
    Compare(commands::compare::Args),
    /// 3D LiDAR curb detection (simulate, detect, eval).
    Lidar(commands::lidar::Args),
    /// Benchmarks.
    Bench(commands::bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => commands::simulate::run(a),
        Command::Check(a) => commands::check::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => commands::train::run(a),
        Command::Val(a) => commands::val::run(a),
        #[cfg(feature = "train")]
        Command::Export(a) => commands::export::run(a),
        Command::Predict(a) => commands::predict::run(a),
        Command::Features(a) => commands::features::run(a),
        Command::Compare(a) => commands::compare::run(a),
        Command::Lidar(a) => commands::lidar::run(a),
        Command::Bench(a) => commands::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(curbfuse_cli::exit_code(&e))
        }
    }
}
