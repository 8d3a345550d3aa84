//! `curbfuse bench`: the project's benchmarks in one place: `onnx` (the tract device runtime on
//! an exported model), `sim`, `data` (loader), `train` (training step), `igpr` and `lidar`.
//! Numbers go to stdout (and `--json` where a suite has it).
use std::path::PathBuf;

mod data;
mod igpr;
mod lidar;
mod onnx;
mod sim;
#[cfg(feature = "train")]
mod train;

/// Arguments of `curbfuse bench`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The suite to run.
    #[command(subcommand)]
    suite: Suite,
}

#[derive(Debug, clap::Subcommand)]
enum Suite {
    /// tract on an exported `.onnx`: batch-1 latency (median, p99) and batch-32 throughput.
    Onnx(onnx::Args),
    /// Simulator frames/s (camera 225×225 + Leddar, files written).
    Sim(sim::Args),
    /// Loader: cache build, then cache read + augment + normalize frames/s and peak RSS.
    Data(DataArgs),
    /// Training step images/s (burn), to compare with bench/pytorch_train.py.
    #[cfg(feature = "train")]
    Train(train::Args),
    /// iGPR: Leddar feature time per frame, GP fit+predict at N = 500, accuracy on simulated truth.
    Igpr(igpr::Args),
    /// LiDAR pipeline: ms per ~120 000-point frame and points/s.
    Lidar(lidar::Args),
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
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    match args.suite {
        Suite::Onnx(a) => onnx::run(a),
        Suite::Sim(a) => sim::run(a),
        Suite::Data(a) => {
            let tmp;
            let work = match &a.work {
                Some(w) => w.clone(),
                None => {
                    tmp = tempfile::tempdir()?;
                    tmp.path().to_path_buf()
                }
            };
            data::run_loader_bench(&work, a.frames, a.threads)
        }
        #[cfg(feature = "train")]
        Suite::Train(a) => train::run(a),
        Suite::Igpr(a) => igpr::run(a),
        Suite::Lidar(a) => lidar::run(a),
    }
}
