//! The one evaluation path after the logits: dataset → samples → preprocessing (curb-data) →
//! logits from any [`LogitsSource`] (burn weights or an `.onnx` under tract) → predictions →
//! report, policy, JSON and PNGs. `val` on burn weights and on ONNX differ only in the source.
use std::path::{Path, PathBuf};

use anyhow::Context;
use curb_data::pairing::{PairingMode, default_mode};
use curb_data::preprocess::load_gray_frame;
use curb_data::{Dataset, GrayFrame, Label, Preprocess, Sample, Split};
use curb_infer::{Batch, Branches, OnnxModel};
use curb_report::{KOfN, PolicyReport, Prediction, Report};

use crate::bad_input;

/// Anything that turns a batch of preprocessed frames into logits [negative, positive].
pub trait LogitsSource {
    /// Which inputs the model reads.
    fn branches(&self) -> Branches;
    /// The preprocessing the model was trained with.
    fn preprocess(&self) -> Preprocess;
    /// Logits of every frame in `batch`.
    fn logits(&mut self, batch: &Batch) -> anyhow::Result<Vec<[f32; 2]>>;
    /// A short name of the runtime (`tract`, `burn`), for messages.
    fn runtime(&self) -> &'static str;
}

impl LogitsSource for OnnxModel {
    fn branches(&self) -> Branches {
        OnnxModel::branches(self)
    }
    fn preprocess(&self) -> Preprocess {
        OnnxModel::preprocess(self)
    }
    fn logits(&mut self, batch: &Batch) -> anyhow::Result<Vec<[f32; 2]>> {
        Ok(self.run(batch)?)
    }
    fn runtime(&self) -> &'static str {
        "tract"
    }
}

/// Burn weights (a training checkpoint) as a logits source.
#[cfg(feature = "train")]
pub struct BurnSource(pub curb_model::Trained);

#[cfg(feature = "train")]
impl LogitsSource for BurnSource {
    fn branches(&self) -> Branches {
        self.0.branches()
    }
    fn preprocess(&self) -> Preprocess {
        self.0.preprocess
    }
    fn logits(&mut self, batch: &Batch) -> anyhow::Result<Vec<[f32; 2]>> {
        Ok(self
            .0
            .try_logits(batch.image(), batch.leddar(), batch.len())?)
    }
    fn runtime(&self) -> &'static str {
        "burn"
    }
}

/// Open a model for evaluation: `.onnx` → tract; anything else → burn weights (needs the
/// `train` feature).
pub fn open_model(path: &Path, threads: usize) -> anyhow::Result<Box<dyn LogitsSource>> {
    if path.extension().is_some_and(|e| e == "onnx") {
        let m = OnnxModel::load(
            path,
            curb_infer::InferOptions {
                threads,
                batch: None,
            },
        )
        .map_err(bad_input)?;
        return Ok(Box::new(m));
    }
    #[cfg(feature = "train")]
    {
        let t = curb_model::Trained::load(path).map_err(|e| {
            if e.is_bad_input() {
                bad_input(e)
            } else {
                anyhow::Error::new(e)
            }
        })?;
        Ok(Box::new(BurnSource(t)))
    }
    #[cfg(not(feature = "train"))]
    {
        Err(bad_input(anyhow::anyhow!(
            "{}: this curbfuse is a device build (no burn); give an exported .onnx model",
            path.display()
        )))
    }
}

/// Which frames to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitSel {
    /// The validation split (the `split` column, else the seeded stratified split).
    Val,
    /// The training split.
    Train,
    /// Every frame.
    All,
}

/// Options of [`evaluate_dataset`].
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Frames per forward pass.
    pub batch_size: usize,
    /// Which frames.
    pub split: SplitSel,
    /// Seed of the pairing draw and of the stratified split (use the training run's).
    pub seed: u64,
    /// Pairing mode; `None` = the model's branches decide (fusion: the dataset default).
    pub pairing: Option<PairingMode>,
    /// k-of-n warning policy to evaluate on the sessions.
    pub policy: Option<KOfN>,
    /// Frame period used for walking time when timestamps are missing, milliseconds.
    pub frame_period_ms: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            batch_size: 32,
            split: SplitSel::Val,
            seed: 0,
            pairing: None,
            policy: None,
            frame_period_ms: 100.0,
        }
    }
}

/// One misclassified frame kept for the error grid.
#[derive(Debug, Clone)]
pub struct ErrorFrame {
    /// How wrong: |truth − p_positive|.
    pub wrongness: f32,
    /// The gray frame the model saw, if any.
    pub image: Option<GrayFrame>,
    /// The raw Leddar distances, metres, if any.
    pub leddar: Option<curb_data::LeddarDistances>,
    /// Caption.
    pub caption: String,
}

/// Everything an evaluation produced.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// One prediction per evaluated frame, in dataset order.
    pub predictions: Vec<Prediction>,
    /// The report.
    pub report: Report,
    /// The warning-policy report, when a policy was given.
    pub policy: Option<PolicyReport>,
    /// The runtime that produced the logits.
    pub runtime: &'static str,
    /// Up to 16 worst misclassified frames.
    pub errors: Vec<ErrorFrame>,
}

impl Evaluation {
    /// The `--json` document: the report's keys, plus `"policy"` when a policy was evaluated.
    pub fn to_json(&self) -> String {
        let mut v = serde_json::to_value(&self.report).unwrap_or_default();
        if let (Some(p), Some(obj)) = (&self.policy, v.as_object_mut()) {
            obj.insert("policy".into(), serde_json::to_value(p).unwrap_or_default());
        }
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }

    /// The terminal summary: report, then policy.
    pub fn to_text(&self) -> String {
        let mut s = self.report.to_text();
        if let Some(p) = &self.policy {
            s.push_str(&p.to_text());
        }
        s
    }
}

/// The samples of `ds` a model with `branches` is evaluated on, with the split applied.
pub fn select_samples(
    ds: &Dataset,
    branches: Branches,
    opts: &EvalOptions,
) -> anyhow::Result<Vec<Sample>> {
    let mode = match opts.pairing {
        Some(m) => m,
        None => match branches {
            Branches::Camera => PairingMode::CameraOnly,
            Branches::Leddar => PairingMode::LeddarOnly,
            Branches::Fusion => default_mode(ds),
        },
    };
    if branches.uses_camera() && ds.camera.is_none() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: a {branches} model needs camera frames (camera.csv)",
            ds.root.display()
        )));
    }
    if branches.uses_leddar() && ds.leddar.is_none() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: a {branches} model needs Leddar frames (leddar.csv or LJR)",
            ds.root.display()
        )));
    }
    let samples = curb_data::pair(ds, mode, opts.seed)?;
    let keep = match opts.split {
        SplitSel::All => return Ok(samples),
        SplitSel::Val => Split::Val,
        SplitSel::Train => Split::Train,
    };
    let splits = curb_data::split::assign_splits(
        &samples,
        curb_data::split::DEFAULT_VAL_FRACTION,
        opts.seed,
    );
    Ok(samples
        .into_iter()
        .zip(splits)
        .filter(|(_, s)| *s == keep)
        .map(|(x, _)| x)
        .collect())
}

fn sample_id(ds: &Dataset, s: &Sample) -> String {
    if let Some(rec) = s.camera.and_then(|i| ds.camera.as_ref()?.get(i)) {
        return rec.path.display().to_string();
    }
    match (&s.session, s.timestamp_ms) {
        (Some(sess), Some(t)) => format!("{sess}@{t}"),
        _ => match s.leddar.and_then(|i| ds.leddar.as_ref()?.get(i)) {
            Some(rec) => format!("leddar line {}", rec.line),
            None => String::new(),
        },
    }
}

/// Load the raw inputs of one sample: the gray frame and the Leddar distances it needs.
pub fn sample_inputs(
    ds: &Dataset,
    s: &Sample,
    branches: Branches,
) -> anyhow::Result<(Option<GrayFrame>, Option<curb_data::LeddarDistances>)> {
    let image = if branches.uses_camera() {
        let rec = s
            .camera
            .and_then(|i| ds.camera.as_ref()?.get(i))
            .context("sample without a camera frame")?;
        Some(load_gray_frame(&ds.image_path(rec))?)
    } else {
        None
    };
    let leddar = if branches.uses_leddar() {
        let rec = s
            .leddar
            .and_then(|i| ds.leddar.as_ref()?.get(i))
            .context("sample without a Leddar frame")?;
        Some(rec.distances)
    } else {
        None
    };
    Ok((image, leddar))
}

/// Evaluate `source` on the dataset at `dataset_dir`: predictions, report, optional policy.
pub fn evaluate_dataset(
    source: &mut dyn LogitsSource,
    dataset_dir: &Path,
    opts: &EvalOptions,
) -> anyhow::Result<Evaluation> {
    let ds = Dataset::open(dataset_dir)?;
    let branches = source.branches();
    let pre = source.preprocess();
    let samples = select_samples(&ds, branches, opts)?;
    if samples.is_empty() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: no frames to evaluate (split {:?})",
            dataset_dir.display(),
            opts.split
        )));
    }
    let bs = opts.batch_size.max(1);
    let mut predictions = Vec::with_capacity(samples.len());
    let mut errors: Vec<ErrorFrame> = Vec::new();
    let mut batch = Batch::new();
    for chunk in samples.chunks(bs) {
        batch.clear();
        let mut raw = Vec::with_capacity(chunk.len());
        for s in chunk {
            let (img, led) = sample_inputs(&ds, s, branches)?;
            batch.push(branches, &pre, img.as_ref(), led.as_ref())?;
            raw.push((img, led));
        }
        let logits = source.logits(&batch)?;
        anyhow::ensure!(
            logits.len() == chunk.len(),
            "{} returned {} logits for {} frames",
            source.runtime(),
            logits.len(),
            chunk.len()
        );
        for ((s, l), (img, led)) in chunk.iter().zip(logits).zip(raw) {
            let mut p = Prediction::from_logits(s.label, l, sample_id(&ds, s));
            p.session = s.session.clone();
            p.timestamp_ms = s.timestamp_ms;
            p.tags = s.tags.clone();
            if p.predicted != p.truth {
                let t = if p.truth == Label::Positive { 1.0 } else { 0.0 };
                errors.push(ErrorFrame {
                    wrongness: (t - p.p_positive).abs(),
                    image: img,
                    leddar: led,
                    caption: format!("truth {}, p={:.2}, {}", p.truth, p.p_positive, p.id),
                });
                if errors.len() > 64 {
                    keep_worst(&mut errors);
                }
            }
            predictions.push(p);
        }
    }
    keep_worst(&mut errors);
    let report = curb_report::evaluate(&predictions);
    let policy = match opts.policy {
        Some(k) => Some(curb_report::evaluate_policy(
            &predictions,
            k,
            opts.frame_period_ms,
        )?),
        None => None,
    };
    Ok(Evaluation {
        predictions,
        report,
        policy,
        runtime: source.runtime(),
        errors,
    })
}

fn keep_worst(errors: &mut Vec<ErrorFrame>) {
    errors.sort_by(|a, b| b.wrongness.total_cmp(&a.wrongness));
    errors.truncate(16);
}

/// Write the `--json` file.
pub fn write_json(eval: &Evaluation, path: &Path) -> anyhow::Result<()> {
    write_report(path, &eval.to_json())
}

/// Write the `--predictions` CSV: one row per evaluated frame (see `curb_report::predictions`).
pub fn write_predictions(eval: &Evaluation, path: &Path) -> anyhow::Result<()> {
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

/// Write `confusion_matrix.png` and `val_errors.png` into `dir`; returns the files written.
/// A build without plots (the device build) writes nothing.
pub fn write_plots(eval: &Evaluation, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    #[cfg(feature = "train")]
    {
        use curb_report::plots;
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
        let cm = dir.join("confusion_matrix.png");
        plots::plot_confusion(&cm, &eval.report)?;
        let frames: Vec<plots::ErrorFrame> = eval
            .errors
            .iter()
            .map(|e| plots::ErrorFrame {
                image: e.image.as_ref().map(|g| g.0.clone()),
                leddar: e.leddar,
                caption: e.caption.clone(),
            })
            .collect();
        let errs = dir.join("val_errors.png");
        plots::plot_errors(&errs, &frames)?;
        Ok(vec![cm, errs])
    }
    #[cfg(not(feature = "train"))]
    {
        let _ = (eval, dir);
        Ok(Vec::new())
    }
}
