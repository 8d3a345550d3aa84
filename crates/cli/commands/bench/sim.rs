//! `curbfuse bench sim`: simulator throughput (frames/s, camera PNG + Leddar + CSV rows written)
//! into a temporary directory that is removed afterwards.
use std::path::PathBuf;
use std::time::Instant;

use curb_sim::SimConfig;

use crate::shared::{load_config, sim_error, with_threads};

/// Arguments of `curbfuse bench sim`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Frames to simulate and write.
    #[arg(long, default_value_t = 4000)]
    pub(crate) frames: u64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Simulator configuration (TOML); defaults when omitted.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub(crate) threads: Option<usize>,
}

/// One simulator benchmark measurement.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BenchSimResult {
    /// Frames written.
    pub(crate) frames: u64,
    /// Worker threads used.
    pub(crate) threads: usize,
    /// Wall-clock seconds for simulating and writing everything.
    pub(crate) seconds: f64,
    /// Frames per second.
    pub(crate) frames_per_s: f64,
    /// Bytes written (images + CSVs + metadata).
    pub(crate) bytes: u64,
}

fn dir_bytes(p: &std::path::Path) -> u64 {
    let mut total = 0;
    if let Ok(rd) = std::fs::read_dir(p) {
        for e in rd.flatten() {
            match e.metadata() {
                Ok(m) if m.is_dir() => total += dir_bytes(&e.path()),
                Ok(m) => total += m.len(),
                Err(_) => {}
            }
        }
    }
    total
}

/// Simulate `frames` frames with `cfg` into a fresh temporary directory and time it.
pub(crate) fn bench_sim(
    cfg: &SimConfig,
    frames: u64,
    seed: u64,
    threads: Option<usize>,
) -> anyhow::Result<BenchSimResult> {
    let dir = std::env::temp_dir().join(format!(
        "curbfuse-bench-sim-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    let result = with_threads(threads, || {
        let n = rayon::current_num_threads();
        let t = Instant::now();
        let r = curb_sim::simulate(cfg, &dir, frames, seed, &mut |_| {});
        (r, t.elapsed().as_secs_f64(), n)
    });
    let bytes = dir_bytes(&dir);
    let _ = std::fs::remove_dir_all(&dir);
    let (r, seconds, n) = result?;
    let summary = r.map_err(sim_error)?;
    Ok(BenchSimResult {
        frames: summary.frames,
        threads: n,
        seconds,
        frames_per_s: summary.frames as f64 / seconds.max(1e-9),
        bytes,
    })
}

/// Run the benchmark and print one line.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let cfg = load_config(args.config.as_deref())?;
    let r = bench_sim(&cfg, args.frames, args.seed, args.threads)?;
    outln!(
        "bench sim: {} frames ({}x{}{}) in {:.2} s on {} threads = {:.0} frames/s, {:.1} MB written",
        r.frames,
        cfg.camera.width,
        cfg.camera.height,
        if cfg.camera.rgb { " rgb" } else { " gray" },
        r.seconds,
        r.threads,
        r.frames_per_s,
        r.bytes as f64 / 1e6
    )?;
    Ok(())
}
