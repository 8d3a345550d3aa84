//! `curbfuse bench`: the project's benchmarks in one place. `curbfuse bench --model FILE.onnx`
//! measures the tract device runtime; the suites measure the simulator, the loader, the training
//! step, iGPR and the LiDAR pipeline. Numbers go to stdout (and `--json` where a suite has it).
use std::path::PathBuf;

use super::{bench_igpr, bench_lidar, bench_onnx, bench_sim};

/// Arguments of `curbfuse bench`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// A suite; without one, `--model` benchmarks an exported model under tract.
    #[command(subcommand)]
    suite: Option<Suite>,
    /// Exported `.onnx` model: tract batch-1 latency (median, p99) and batch-32 throughput.
    #[arg(long)]
    model: Option<PathBuf>,
    /// tract threads for `--model` (1 = the device default).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Write the `--model` figures as JSON (`{"batch1_median_ms", "batch1_p99_ms",
    /// "batch32_fps", "threads", "batch1_symbolic_median_ms"}`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// With `--model`: also time every node of tract's batch-1 plan and print where the time
    /// goes (per node and per operator kind).
    #[arg(long)]
    profile: bool,
}

#[derive(Debug, clap::Subcommand)]
enum Suite {
    /// Simulator frames/s (camera 225×225 + Leddar, files written).
    Sim(bench_sim::Args),
    /// Loader: cache build, then cache read + augment + normalize frames/s and peak RSS.
    Data(DataArgs),
    /// Training step images/s (burn), to compare with bench/pytorch_train.py.
    #[cfg(feature = "train")]
    Train(super::bench_train::Args),
    /// iGPR: Leddar feature time per frame, GP fit+predict at N = 500, accuracy on simulated truth.
    Igpr(bench_igpr::Args),
    /// LiDAR pipeline: ms per ~120 000-point frame and points/s.
    Lidar(bench_lidar::Args),
}

#[derive(Debug, clap::Args)]
struct DataArgs {
    /// Camera frames in the synthetic dataset.
    #[arg(long, default_value_t = 40_000)]
    frames: usize,
    /// rayon threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Scratch directory (a temp dir when omitted).
    #[arg(long)]
    work: Option<PathBuf>,
}

/// Run the chosen benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.suite {
        Some(Suite::Sim(a)) => bench_sim::run(a),
        Some(Suite::Data(a)) => {
            let tmp;
            let work = match &a.work {
                Some(w) => w.clone(),
                None => {
                    tmp = tempfile::tempdir()?;
                    tmp.path().to_path_buf()
                }
            };
            super::bench_data::run_loader_bench(&work, a.frames, a.threads)
        }
        #[cfg(feature = "train")]
        Some(Suite::Train(a)) => super::bench_train::run(a),
        Some(Suite::Igpr(a)) => bench_igpr::run(a),
        Some(Suite::Lidar(a)) => bench_lidar::run(a),
        None => match &args.model {
            Some(m) => bench_onnx::run(m, args.threads, args.json.as_deref(), args.profile),
            None => Err(crate::bad_input(anyhow::anyhow!(
                "give --model FILE.onnx or a suite (sim, data, train, igpr, lidar); see --help"
            ))),
        },
    }
}
