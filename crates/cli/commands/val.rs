//! `curbfuse val`: evaluate burn weights or an exported `.onnx` (tract) on a dataset. Both go
//! through `crate::eval`, so the same frames give the same report whichever runtime ran them.
use std::path::PathBuf;

use curb_report::KOfN;

use crate::bad_input;
use crate::eval::{self, EvalOptions, SplitSel};

/// Arguments of `curbfuse val`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model: an exported `.onnx` (tract), or burn weights (`runs/train/x/weights/best`).
    #[arg(long)]
    pub model: PathBuf,
    /// The dataset directory (walker-dataset v1).
    #[arg(long)]
    pub data: PathBuf,
    /// Write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV row per evaluated frame to this file: id, session, timestamp_ms, truth,
    /// predicted, p_positive, both logits, then the frame's tags.
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// Warning policy on sequences, e.g. `3-of-5`: warn when k of the last n frames of a
    /// session are positive; reports misses, false alarms per hour and the warning delay.
    #[arg(long, value_name = "K-of-N")]
    pub policy: Option<String>,
    /// Which frames to evaluate.
    #[arg(long, value_enum, default_value = "val")]
    pub split: SplitSel,
    /// Seed of the pairing draw and stratified split (use the training run's seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frames per forward pass.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// tract worker threads (ONNX models).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Write confusion_matrix.png and val_errors.png into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Frame period for walking time when timestamps are missing, milliseconds.
    #[arg(long, default_value_t = 100.0)]
    pub frame_period_ms: f64,
}

/// Run the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let policy = match &args.policy {
        Some(p) => Some(p.parse::<KOfN>().map_err(bad_input)?),
        None => None,
    };
    if args.batch == 0 {
        return Err(bad_input(anyhow::anyhow!("--batch must be at least 1")));
    }
    let mut source = eval::open_model(&args.model, args.threads.max(1))?;
    let opts = EvalOptions {
        batch_size: args.batch,
        split: args.split,
        seed: args.seed,
        pairing: None,
        policy,
        frame_period_ms: args.frame_period_ms,
    };
    let ev = eval::evaluate_dataset(source.as_mut(), &args.data, &opts)?;
    println!(
        "{} ({}, {} model) on {}",
        args.model.display(),
        ev.runtime,
        source.branches(),
        args.data.display()
    );
    print!("{}", ev.to_text());
    if let Some(j) = &args.json {
        eval::write_json(&ev, j)?;
        println!("report written to {}", j.display());
    }
    if let Some(p) = &args.predictions {
        eval::write_predictions(&ev, p)?;
        println!(
            "{} predictions written to {}",
            ev.predictions.len(),
            p.display()
        );
    }
    if let Some(dir) = &args.out {
        for f in eval::write_plots(&ev, dir)? {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}
