//! `curbfuse simulate`: write a simulated walker-dataset v1 directory (camera + Leddar of the same
//! scenes, or two unpaired streams).
use std::path::PathBuf;

use anyhow::Context;
use curb_sim::SimConfig;

use crate::bad_input;
use crate::progress::Progress;

/// Arguments of `curbfuse simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output dataset directory (created; must be empty unless --exist-ok).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames per stream.
    #[arg(long)]
    pub frames: u64,
    /// Seed of the walks; same seed and config give byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulator configuration (TOML, see configs/sim.toml); defaults when omitted.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write camera and Leddar as separate walks (own sessions and timestamps).
    #[arg(long)]
    pub unpaired: bool,
    /// Write into a non-empty directory (files of the same names are replaced).
    #[arg(long)]
    pub exist_ok: bool,
    /// Worker threads (default: rayon's, i.e. all cores); the output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Load the configuration of `--config`, or the default; errors are bad input (exit 2).
pub fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<SimConfig> {
    match path {
        Some(p) => SimConfig::load(p).map_err(sim_error),
        None => Ok(SimConfig::default()),
    }
}

/// Map a curb-sim error to the CLI's exit codes: configuration and output-directory problems
/// are bad input (2); I/O and encoding failures are internal (1).
pub fn sim_error(e: curb_sim::Error) -> anyhow::Error {
    match e {
        curb_sim::Error::Config { .. }
        | curb_sim::Error::ConfigParse { .. }
        | curb_sim::Error::OutDirNotEmpty { .. }
        | curb_sim::Error::OutNotDir { .. } => bad_input(e),
        other => anyhow::Error::new(other),
    }
}

/// Run `f` on a rayon pool of `threads` workers (or the global pool).
pub fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> anyhow::Result<T> {
    match threads {
        Some(0) => Err(bad_input(anyhow::anyhow!("--threads must be at least 1"))),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the worker threads")?;
            Ok(pool.install(f))
        }
        None => Ok(f()),
    }
}

/// Run the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = load_config(args.config.as_deref())?;
    if args.unpaired {
        cfg.unpaired = true;
    }
    cfg.check().map_err(sim_error)?;
    if args.frames == 0 {
        return Err(bad_input(anyhow::anyhow!("--frames must be at least 1")));
    }
    curb_sim::check_out_dir(&args.out, args.exist_ok).map_err(sim_error)?;
    let mut bar = Progress::new("simulate", args.frames);
    let summary = with_threads(args.threads, || {
        curb_sim::simulate(&cfg, &args.out, args.frames, args.seed, &mut |done| {
            bar.set(done, "")
        })
    })?
    .map_err(sim_error)?;
    let secs = bar.finish();
    println!(
        "simulate: wrote {} frames per stream ({} positive, {} negative, {} sessions, {}) to {} in {:.1} s ({:.0} frames/s)",
        summary.frames,
        summary.positives,
        summary.negatives,
        summary.sessions,
        if summary.unpaired {
            "unpaired"
        } else {
            "paired"
        },
        args.out.display(),
        secs,
        summary.frames as f64 / secs.max(1e-9)
    );
    Ok(())
}
