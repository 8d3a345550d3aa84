//! `curbfuse simulate`: write a simulated walker-dataset v1 directory (camera + Leddar of the same
//! scenes, or two unpaired streams).
use std::path::PathBuf;

use crate::bad_input;
use crate::progress::Progress;
use crate::shared::{load_config, sim_error, with_threads};

/// Arguments of `curbfuse simulate`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Output dataset directory (created; must be empty unless --exist-ok).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Frames per stream.
    #[arg(long)]
    pub(crate) frames: u64,
    /// Seed of the walks; same seed and config give byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Simulator configuration (TOML, see configs/sim.toml); defaults when omitted.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Write camera and Leddar as separate walks (own sessions and timestamps).
    #[arg(long)]
    pub(crate) unpaired: bool,
    /// Domain variety: each walk draws its own camera and Leddar unit (`[variety]` ranges).
    #[arg(long)]
    pub(crate) variety: bool,
    /// Write into a non-empty directory (files of the same names are replaced).
    #[arg(long)]
    pub(crate) exist_ok: bool,
    /// Worker threads (default: rayon's, i.e. all cores); the output does not depend on it.
    #[arg(long)]
    pub(crate) threads: Option<usize>,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = load_config(args.config.as_deref())?;
    if args.unpaired {
        cfg.unpaired = true;
    }
    if args.variety {
        cfg.variety.enabled = true;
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
    outln!(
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
    )?;
    Ok(())
}
