//! `curbfuse export`: burn weights → ONNX per the model I/O contract, with `model.json` beside.
use std::path::PathBuf;

use crate::bad_input;

/// Arguments of `curbfuse export`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The weights: `runs/train/x/weights/best` (a checkpoint, `.ckpt` optional) or a run dir.
    #[arg(long)]
    pub(crate) weights: PathBuf,
    /// Output file; default `best.onnx` (the weights' stem) in the run directory.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Decision threshold on p(positive) to record in the model (default: the checkpoint's, 0.5
    /// unless its run chose one for a target recall), e.g. the one `val --target-recall` chose.
    #[arg(long)]
    pub(crate) threshold: Option<f64>,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let mut trained = curb_model::Trained::load(&args.weights).map_err(|e| {
        if e.is_bad_input() {
            bad_input(e)
        } else {
            anyhow::Error::new(e)
        }
    })?;
    if let Some(t) = args.threshold {
        curb_data::contract::check_threshold(t)
            .map_err(|m| bad_input(anyhow::anyhow!("--threshold: {m}")))?;
        trained.header.decision_threshold = t;
    }
    let out = args.out.unwrap_or_else(|| default_out(&trained.path));
    let ex = curb_model::export::export_trained(&trained, &out, env!("CARGO_PKG_VERSION"))?;
    outln!(
        "exported {} ({} model, decision threshold {}, {} bytes) to {} (+ {})",
        trained.path.display(),
        ex.meta.branches,
        ex.meta.decision_threshold,
        ex.bytes.len(),
        out.display(),
        curb_model::export::sidecar_path(&out).display()
    )?;
    if let Some(e) = &ex.dynamic_export_error {
        outln!(
            "note: burn-onnx export_dynamic failed ({e}); exported at batch 1 and made the batch \
             axis symbolic"
        )?;
    }
    Ok(())
}

/// `runs/train/x/weights/best.ckpt` → `runs/train/x/best.onnx`; elsewhere beside the file.
fn default_out(ckpt: &std::path::Path) -> PathBuf {
    let stem = ckpt
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    let dir = ckpt.parent().unwrap_or(std::path::Path::new("."));
    let dir = if dir.file_name().is_some_and(|n| n == "weights") {
        dir.parent().unwrap_or(dir)
    } else {
        dir
    };
    dir.join(format!("{stem}.onnx"))
}
