//! `curbfuse val`: evaluate burn weights or an exported `.onnx` (tract) on a dataset. Both go
//! through `crate::eval`, so the same frames give the same report whichever runtime ran them.
use std::path::PathBuf;

use curb_report::eval::{EvalOptions, SplitChoice};

use crate::bad_input;
use crate::eval::{self, ValOptions};

/// Arguments of `curbfuse val`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The model: an exported `.onnx` (tract), or burn weights (`runs/train/x/weights/best`).
    #[arg(long)]
    pub(crate) model: PathBuf,
    /// The dataset directory (walker-dataset v1).
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
    /// Write one CSV row per evaluated frame to this file: id, session, timestamp_ms, truth,
    /// predicted, p_positive, both logits, then the frame's tags.
    #[arg(long)]
    pub(crate) predictions: Option<PathBuf>,
    /// Warning policy on sequences, e.g. `3-of-5`: warn when k of the last n frames of a
    /// session are positive; reports misses, false alarms per hour and the warning delay.
    #[arg(long, value_name = "K-of-N")]
    pub(crate) policy: Option<String>,
    /// Which frames to evaluate: `auto` (the run's own val split on the dataset it was trained
    /// on, every frame of any other dataset), `val`, `train` or `all`. The split uses the run's
    /// own pairing, val fraction and seed, recorded in the checkpoint and the ONNX metadata.
    #[arg(long, default_value = "auto")]
    pub(crate) split: SplitChoice,
    /// Seed of the pairing draw and stratified split (default: the run's own).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Frames per forward pass.
    #[arg(long, default_value_t = 32, alias = "batch")]
    pub(crate) batch_size: usize,
    /// Threads for an ONNX model: frames run side by side, one plan state per thread.
    #[arg(long, default_value_t = 1)]
    pub(crate) threads: usize,
    /// Where burn weights run: `cpu`, `wgpu`, `cuda`, `cuda:N` (GPU backends need the build's
    /// `wgpu` or `cuda` feature); an `.onnx` model always runs on tract.
    #[cfg(feature = "train")]
    #[arg(long, default_value = "cpu")]
    pub(crate) device: curb_model::DeviceChoice,
    /// Write confusion_matrix.png, val_errors.png, pr_curve.png and reliability.png into this
    /// directory.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Frame period for walking time when timestamps are missing, milliseconds.
    #[arg(long, default_value_t = 100.0)]
    pub(crate) frame_period_ms: f64,
    /// Decide at this threshold on p(positive) instead of the model's own (0.5 unless its run
    /// chose one for a target recall).
    #[arg(long, conflicts_with = "target_recall")]
    pub(crate) threshold: Option<f64>,
    /// Choose the threshold on the evaluated frames that reaches this positive recall, report
    /// the precision it costs and its 95 % margin, and decide at it (apply it to a model with
    /// `curbfuse export --threshold T`).
    #[arg(long, value_name = "RECALL")]
    pub(crate) target_recall: Option<f64>,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let policy = eval::parse_policy(args.policy.as_deref())?;
    if args.batch_size == 0 {
        return Err(bad_input(anyhow::anyhow!(
            "--batch-size must be at least 1"
        )));
    }
    if let Some(t) = args.threshold {
        curb_data::contract::check_threshold(t)
            .map_err(|m| bad_input(anyhow::anyhow!("--threshold: {m}")))?;
    }
    if let Some(r) = args.target_recall
        && !(r > 0.0 && r <= 1.0)
    {
        return Err(bad_input(anyhow::anyhow!(
            "--target-recall must be in (0, 1], got {r}"
        )));
    }
    #[cfg(feature = "train")]
    let mut model = eval::open_model_on(&args.model, args.threads.max(1), args.device)?;
    #[cfg(not(feature = "train"))]
    let mut model = eval::open_model(&args.model, args.threads.max(1))?;
    let opts = ValOptions {
        split: args.split,
        seed: args.seed,
        eval: EvalOptions {
            batch_size: args.batch_size,
            policy,
            frame_period_ms: args.frame_period_ms,
            threshold: args.threshold,
            target_recall: args.target_recall,
            ..EvalOptions::default()
        },
    };
    let v = eval::evaluate_dataset(&mut model, &args.data, &opts)?;
    outln!(
        "{} ({}, {} model) on {}",
        args.model.display(),
        v.eval.runtime,
        model.source.branches(),
        args.data.display()
    )?;
    out!("{}", v.to_text())?;
    if let Some(j) = &args.json {
        eval::write_json(&v, j)?;
        outln!("report written to {}", j.display())?;
    }
    if let Some(p) = &args.predictions {
        eval::write_predictions(&v.eval, p)?;
        outln!(
            "{} predictions written to {}",
            v.eval.predictions.len(),
            p.display()
        )?;
    }
    if let Some(dir) = &args.out {
        for f in eval::write_plots(&v.eval, dir)? {
            outln!("wrote {}", f.display())?;
        }
    }
    Ok(())
}
