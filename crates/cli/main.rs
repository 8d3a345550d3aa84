//! The `curbfuse` binary: glue that brings the crates together, one module per command
//! (`commands/`, command groups as folders), helpers several commands share in `shared`.
//!
//! Every command returns `anyhow::Result`; [`exit_code`] maps errors to the documented exit
//! codes (0 ok, 2 bad input, 1 internal error); a closed stdout ends a command quietly with 0.
#![warn(unreachable_pub)]
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[macro_use]
mod output;
mod commands;
mod eval;
mod progress;
mod shared;

/// Training allocates and frees tensors of tens of MiB every step; glibc's malloc returns them
/// to the kernel each time (mmap/munmap and page faults took a quarter of a step's time), while
/// mimalloc keeps them for reuse. Device builds (no `train`) keep the system allocator.
#[cfg(feature = "train")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Keep freed memory committed for reuse: never purge it (`purge_delay = -1`) and commit arenas
/// eagerly. With mimalloc's defaults the kernel still zeroed fresh pages for a sixth of a training
/// step; `curbfuse bench train --batchnorm` went from 75 to 96 images/s. The environment
/// variables `MIMALLOC_PURGE_DELAY` and `MIMALLOC_ARENA_EAGER_COMMIT` still override these
/// defaults.
#[cfg(feature = "train")]
#[allow(unsafe_code)]
fn tune_allocator() {
    // Numbers of `mi_option_e` in mimalloc v3's mimalloc.h (libmimalloc-sys 0.1.49, pinned by
    // Cargo.lock): arena_eager_commit = 4, purge_delay = 15.
    const ARENA_EAGER_COMMIT: libmimalloc_sys::mi_option_t = 4;
    const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    // SAFETY: `mi_option_set_default` only stores an integer in mimalloc's option table. It is not
    // thread safe, and this runs first in `main`, before any other thread exists.
    unsafe {
        libmimalloc_sys::mi_option_set_default(ARENA_EAGER_COMMIT, 1);
        libmimalloc_sys::mi_option_set_default(PURGE_DELAY, -1);
    }
}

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
    /// Build a dataset from a real recording (LeddarSDK .ljr + camera frames, or a ROS 2 bag).
    #[cfg(feature = "import")]
    Import(commands::import::Args),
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
    #[cfg(feature = "train")]
    Compare(commands::compare::Args),
    /// 3D LiDAR curb detection (simulate, detect, eval).
    Lidar(commands::lidar::Args),
    /// Benchmarks.
    Bench(commands::bench::Args),
}

fn main() -> ExitCode {
    #[cfg(feature = "train")]
    tune_allocator();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => commands::simulate::run(a),
        Command::Check(a) => commands::check::run(a),
        #[cfg(feature = "import")]
        Command::Import(a) => commands::import::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => commands::train::run(a),
        Command::Val(a) => commands::val::run(a),
        #[cfg(feature = "train")]
        Command::Export(a) => commands::export::run(a),
        Command::Predict(a) => commands::predict::run(a),
        Command::Features(a) => commands::features::run(a),
        #[cfg(feature = "train")]
        Command::Compare(a) => commands::compare::run(a),
        Command::Lidar(a) => commands::lidar::run(a),
        Command::Bench(a) => commands::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // `curbfuse … | head`: the reader has gone; stop quietly.
        Err(e) if output::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// An error caused by the user's input (exit code 2). Wrap any error in it with
/// `.map_err(bad_input)` or return it directly.
#[derive(Debug)]
pub(crate) struct BadInput(pub(crate) anyhow::Error);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.0)
    }
}

impl std::error::Error for BadInput {}

/// The build the running binary comes from: `release`, or `dev` (the CLI's glue with debug
/// assertions; the hot crates and every dependency optimized as in release, see Cargo.toml).
pub(crate) fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "dev"
    } else {
        "release"
    }
}

/// Mark an error as bad input (exit code 2).
pub(crate) fn bad_input(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.into()))
}

/// Exit code for an error: 2 when any cause is [`BadInput`], a curb-data error or a curb-report
/// bad-input error, else 1.
pub(crate) fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.is::<BadInput>()
            || cause.is::<curb_data::Error>()
            || cause
                .downcast_ref::<curb_report::Error>()
                .is_some_and(curb_report::Error::is_bad_input)
        {
            return 2;
        }
    }
    1
}
