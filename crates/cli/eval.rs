//! Glue around curb-report's evaluation path ([`curb_report::eval`]): open a model (an `.onnx`
//! under tract, or burn weights), choose the frames with the run's own split settings, run, and
//! write the report files. `val` on burn weights and on ONNX differ only in the source.
use std::path::{Path, PathBuf};

use anyhow::Context;
use curb_data::{Dataset, RunSplit};
use curb_infer::OnnxModel;
use curb_report::eval::{self, Chosen, EvalOptions, FrameSelection, LogitsSource, SplitChoice};
use curb_report::{Evaluation, KOfN};

use crate::bad_input;

/// A model opened for evaluation, with the split settings its run recorded.
pub(crate) struct OpenModel {
    /// The logits source (tract or burn).
    pub(crate) source: Box<dyn LogitsSource>,
    /// The run's pairing, split and dataset identity, when the model records them.
    pub(crate) run_split: Option<RunSplit>,
}

/// Open a model for evaluation in a device build (no burn): an `.onnx` under tract, a plan for
/// `curb_infer::FRAMES_BATCH` frames with one state per thread.
#[cfg(not(feature = "train"))]
pub(crate) fn open_model(path: &Path, threads: usize) -> anyhow::Result<OpenModel> {
    match open_onnx(path, threads)? {
        Some(m) => Ok(m),
        None => Err(bad_input(anyhow::anyhow!(
            "{}: this curbfuse is a device build (no burn); give an exported .onnx model",
            path.display()
        ))),
    }
}

/// Open a model for evaluation: an `.onnx` under tract (a plan for `curb_infer::FRAMES_BATCH`
/// frames, one state per thread; any `device` but `cpu` is refused for one), anything else as
/// burn weights on `device`.
#[cfg(feature = "train")]
pub(crate) fn open_model_on(
    path: &Path,
    threads: usize,
    device: curb_model::DeviceChoice,
) -> anyhow::Result<OpenModel> {
    if let Some(m) = open_onnx(path, threads)? {
        if device != curb_model::DeviceChoice::Cpu {
            return Err(bad_input(anyhow::anyhow!(
                "--device {device}: {} is an ONNX model, which runs on tract's CPU plan; \
                 `--device` applies to burn weights",
                path.display()
            )));
        }
        return Ok(m);
    }
    let on = curb_model::device::open(device).map_err(crate::shared::training::model_err)?;
    let t = curb_model::Trained::load_on(path, &on).map_err(crate::shared::training::model_err)?;
    let run_split = t.header.run_split.clone();
    Ok(OpenModel {
        source: Box::new(t),
        run_split,
    })
}

/// The `.onnx` model at `path` under tract, or `None` when `path` is not one.
fn open_onnx(path: &Path, threads: usize) -> anyhow::Result<Option<OpenModel>> {
    if path.extension().is_none_or(|e| e != "onnx") {
        return Ok(None);
    }
    let m = OnnxModel::load(path, curb_infer::InferOptions::frames(threads)).map_err(bad_input)?;
    let run_split = m.meta().run_split.clone();
    Ok(Some(OpenModel {
        source: Box::new(m),
        run_split,
    }))
}

/// Options of [`evaluate_dataset`].
#[derive(Debug, Clone)]
pub(crate) struct ValOptions {
    /// Which frames (`auto`: the run's val split on its own dataset, all frames elsewhere).
    pub(crate) split: SplitChoice,
    /// Overrides the run's seed.
    pub(crate) seed: Option<u64>,
    /// Batching, policy, error frames.
    pub(crate) eval: EvalOptions,
}

/// An evaluation with the frames it ran on.
#[derive(Debug, Clone)]
pub(crate) struct Validated {
    /// What the evaluation produced.
    pub(crate) eval: Evaluation,
    /// Which frames, and why.
    pub(crate) selection: FrameSelection,
}

impl Validated {
    /// The `--json` document: the report's keys, `"selection"`, `"threshold"`,
    /// `"calibration"`, `"operating_point"` when `--target-recall` chose the threshold, and
    /// `"policy"` when a policy was evaluated.
    pub(crate) fn to_json(&self) -> String {
        let mut v = serde_json::to_value(&self.eval.report).unwrap_or_default();
        if let Some(obj) = v.as_object_mut() {
            obj.insert(
                "selection".into(),
                serde_json::to_value(&self.selection).unwrap_or_default(),
            );
            obj.insert("threshold".into(), self.eval.threshold.into());
            obj.insert(
                "calibration".into(),
                serde_json::to_value(&self.eval.calibration).unwrap_or_default(),
            );
            if let Some(op) = &self.eval.operating_point {
                obj.insert(
                    "operating_point".into(),
                    serde_json::to_value(op).unwrap_or_default(),
                );
            }
            if let Some(p) = &self.eval.policy {
                obj.insert("policy".into(), serde_json::to_value(p).unwrap_or_default());
            }
        }
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }

    /// The terminal summary: which frames, the decision threshold, report, calibration,
    /// operating point, then policy.
    pub(crate) fn to_text(&self) -> String {
        let mut s = self.selection.to_text();
        s.push('\n');
        s.push_str(&format!("decision threshold {:.4}\n", self.eval.threshold));
        s.push_str(&self.eval.report.to_text());
        s.push_str(&self.eval.calibration.to_text());
        s.push('\n');
        if let Some(op) = &self.eval.operating_point {
            s.push_str(&op.to_text());
            s.push('\n');
        }
        if let Some(p) = &self.eval.policy {
            s.push_str(&p.to_text());
        }
        s
    }
}

/// Choose the frames of the dataset at `dir` for `model` (see [`curb_report::eval::choose`]).
pub(crate) fn choose(
    ds: &Dataset,
    model: &OpenModel,
    split: SplitChoice,
    seed: Option<u64>,
) -> anyhow::Result<Chosen> {
    eval::choose(
        ds,
        model.source.branches(),
        model.run_split.as_ref(),
        split,
        seed,
    )
    .map_err(report_err)
}

/// Map a curb-report error to the CLI's error (bad input → exit 2).
pub(crate) fn report_err(e: curb_report::Error) -> anyhow::Error {
    if e.is_bad_input() {
        bad_input(e)
    } else {
        anyhow::Error::new(e)
    }
}

/// Evaluate `model` on the dataset at `dataset_dir`: the frames [`choose`] picks, then
/// curb-report's evaluation path.
pub(crate) fn evaluate_dataset(
    model: &mut OpenModel,
    dataset_dir: &Path,
    opts: &ValOptions,
) -> anyhow::Result<Validated> {
    let ds = Dataset::open(dataset_dir)?;
    let chosen = choose(&ds, model, opts.split, opts.seed)?;
    let eval = eval::run(
        model.source.as_mut(),
        &ds,
        &chosen.selection.samples,
        &chosen.indices,
        None,
        &opts.eval,
        None,
    )
    .map_err(report_err)?;
    Ok(Validated {
        eval,
        selection: chosen.info,
    })
}

/// Parse a `--policy K-of-N` value.
pub(crate) fn parse_policy(p: Option<&str>) -> anyhow::Result<Option<KOfN>> {
    p.map(|p| p.parse::<KOfN>().map_err(bad_input)).transpose()
}

/// Write the `--json` file.
pub(crate) fn write_json(v: &Validated, path: &Path) -> anyhow::Result<()> {
    write_report(path, &v.to_json())
}

/// Write the `--predictions` CSV: one row per evaluated frame (see `curb_report::predictions`).
pub(crate) fn write_predictions(eval: &Evaluation, path: &Path) -> anyhow::Result<()> {
    write_report(path, &curb_report::predictions_csv(&eval.predictions)?)
}

/// Write a report file through curb-data's atomic write (temp file, fsync, rename), creating
/// its directory first.
fn write_report(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    }
    Ok(curb_data::write::write_atomic(path, text.as_bytes())?)
}

/// Write `confusion_matrix.png`, `val_errors.png`, `pr_curve.png` and `reliability.png` into
/// `dir`; returns the files written.
/// A build without plots (the device build) writes nothing.
pub(crate) fn write_plots(eval: &Evaluation, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    #[cfg(feature = "train")]
    {
        use curb_report::plots;
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
        let cm = dir.join("confusion_matrix.png");
        plots::plot_confusion(&cm, &eval.report)?;
        let errs = dir.join("val_errors.png");
        plots::plot_errors(&errs, &eval.errors)?;
        let (pr, rel) = (dir.join("pr_curve.png"), dir.join("reliability.png"));
        plots::plot_operating(&pr, &rel, eval)?;
        Ok(vec![cm, errs, pr, rel])
    }
    #[cfg(not(feature = "train"))]
    {
        let _ = (eval, dir);
        Ok(Vec::new())
    }
}
