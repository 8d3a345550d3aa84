//! The one evaluation path: which frames (the run's own split, or every frame of another
//! dataset) → curb-data's loader (the one preprocessing) → logits from any [`LogitsSource`]
//! (burn weights in training and `val`, an `.onnx` under tract) → predictions → report, warning
//! policy and the worst errors. Training's validation, `val`, `compare` and `predict` all call
//! it, so the same frames give the same numbers whichever command or runtime ran them.
use std::time::{Duration, Instant};

use curb_data::contract::RunSplit;
use curb_data::loader::{Batch, Inputs, Loader};
use curb_data::preprocess::IMAGE_PIXELS;
use curb_data::selection::{self, Selection};
use curb_data::{Branches, Dataset, FrameCache, Label, LeddarDistances, Preprocess, Sample, Split};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::metrics::{Prediction, Report, evaluate};
use crate::operating::{Calibration, OperatingPoint, calibration, choose_threshold, redecide};
use crate::policy::{KOfN, PolicyReport, evaluate_policy};

/// The error a [`LogitsSource`] returns (the runtime's own error type, boxed).
pub type SourceError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Anything that turns a batch of preprocessed frames into logits `[negative, positive]`.
pub trait LogitsSource {
    /// Which inputs the model reads.
    fn branches(&self) -> Branches;
    /// The preprocessing the model was trained with.
    fn preprocess(&self) -> Preprocess;
    /// Logits of every frame of `batch` (`images` `[n,1,225,225]`, `leddar` `[n,16]`).
    fn logits(&mut self, batch: &Batch) -> std::result::Result<Vec<[f32; 2]>, SourceError>;
    /// A short name of the runtime (`tract`, `burn`), for messages.
    fn runtime(&self) -> &'static str;
    /// The model's decision threshold on p(positive) (its operating point; 0.5 when it records
    /// none).
    fn threshold(&self) -> f64;
}

/// Which frames to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitChoice {
    /// The run's val split on its own dataset; every frame of any other dataset.
    Auto,
    /// The validation split (the `split` column, else the run's seeded stratified split).
    Val,
    /// The training split.
    Train,
    /// Every frame.
    All,
}

impl SplitChoice {
    /// The spelling on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            SplitChoice::Auto => "auto",
            SplitChoice::Val => "val",
            SplitChoice::Train => "train",
            SplitChoice::All => "all",
        }
    }
}

impl std::str::FromStr for SplitChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(SplitChoice::Auto),
            "val" => Ok(SplitChoice::Val),
            "train" => Ok(SplitChoice::Train),
            "all" => Ok(SplitChoice::All),
            _ => Err(format!(
                "unknown split `{s}` (expected auto, val, train or all)"
            )),
        }
    }
}

/// Which frames an evaluation ran on and why: part of every `val` report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameSelection {
    /// The split evaluated (`val`, `train` or `all`; never `auto`).
    pub split: SplitChoice,
    /// Frames evaluated.
    pub frames: usize,
    /// Samples of the dataset after pairing (all splits).
    pub of: usize,
    /// Whether the dataset is the one the model was trained on (its fingerprint matches).
    pub own_dataset: bool,
    /// Whether the split settings are the run's own (recorded in the model) rather than the
    /// dataset's defaults.
    pub run_settings: bool,
    /// The pairing mode used.
    pub pairing: String,
    /// Share of sessions in val (when the dataset has no split column).
    pub val_fraction: f64,
    /// Seed of the split and of a by-label draw.
    pub seed: u64,
}

impl FrameSelection {
    /// One line for the terminal.
    pub fn to_text(&self) -> String {
        let whose = if self.own_dataset {
            "the run's own dataset"
        } else {
            "a dataset the model was not trained on"
        };
        let how = if self.run_settings {
            "the run's split settings"
        } else {
            "the dataset's default split settings (the model records none)"
        };
        format!(
            "evaluated: {} frames of {} ({} split) of {whose}; {how}: {}, val_fraction {}, seed {}",
            self.frames,
            self.of,
            self.split.as_str(),
            self.pairing,
            self.val_fraction,
            self.seed
        )
    }
}

/// The samples of a dataset chosen for one evaluation.
#[derive(Debug, Clone)]
pub struct Chosen {
    /// Every sample of the dataset under the settings used (all splits).
    pub selection: Selection,
    /// Indices into `selection.samples` of the frames to evaluate, in dataset order.
    pub indices: Vec<usize>,
    /// What was chosen, for the report.
    pub info: FrameSelection,
}

/// Choose the frames a model with `branches` is evaluated on.
///
/// With the run's settings (`run`, from the checkpoint or the ONNX metadata) and the run's own
/// dataset (matching fingerprint), the samples and split are exactly those of training, and
/// [`SplitChoice::Auto`] means its val split. On another dataset the model's branches decide the
/// pairing, the run's val fraction and seed the split, and `Auto` means every frame. Without
/// recorded settings the dataset's defaults are used, and `Auto` means every frame too (whether
/// the dataset is the model's own cannot be told). `seed` overrides the seed.
pub fn choose(
    ds: &Dataset,
    branches: Branches,
    run: Option<&RunSplit>,
    split: SplitChoice,
    seed: Option<u64>,
) -> Result<Chosen> {
    selection::require_streams(ds, branches)?;
    let own = run.is_some_and(|r| !r.dataset.is_empty() && r.dataset == ds.fingerprint());
    let mut settings = match run {
        Some(r) if own => r.clone(),
        Some(r) => RunSplit {
            val_fraction: r.val_fraction,
            seed: r.seed,
            ..selection::default_settings(ds, branches, r.seed)
        },
        None => selection::default_settings(ds, branches, 0),
    };
    if let Some(s) = seed {
        settings.seed = s;
    }
    let sel = selection::select(ds, &settings)?;
    let resolved = match split {
        SplitChoice::Auto if own => SplitChoice::Val,
        SplitChoice::Auto => SplitChoice::All,
        other => other,
    };
    let indices: Vec<usize> = match resolved {
        SplitChoice::Val => sel.indices(Split::Val),
        SplitChoice::Train => sel.indices(Split::Train),
        _ => (0..sel.samples.len()).collect(),
    };
    if indices.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no frames to evaluate ({} split)",
            ds.root.display(),
            resolved.as_str()
        )));
    }
    let info = FrameSelection {
        split: resolved,
        frames: indices.len(),
        of: sel.samples.len(),
        own_dataset: own,
        run_settings: run.is_some(),
        pairing: settings.pairing.to_string(),
        val_fraction: settings.val_fraction,
        seed: settings.seed,
    };
    Ok(Chosen {
        selection: sel,
        indices,
        info,
    })
}

/// Reliability bins of every evaluation's calibration.
pub const CALIBRATION_BINS: usize = 10;

/// Options of [`run`].
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Frames per forward pass.
    pub batch_size: usize,
    /// k-of-n warning policy to evaluate on the sessions.
    pub policy: Option<KOfN>,
    /// Frame period used for walking time when timestamps are missing, milliseconds.
    pub frame_period_ms: f64,
    /// How many of the most confidently wrong frames to keep for the error grid.
    pub worst_errors: usize,
    /// Decide at this threshold on p(positive) instead of the model's own.
    pub threshold: Option<f64>,
    /// Choose the threshold on these frames that reaches this positive recall
    /// ([`crate::operating::choose_threshold`]) and decide at it.
    pub target_recall: Option<f64>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            batch_size: 32,
            policy: None,
            frame_period_ms: 100.0,
            worst_errors: 16,
            threshold: None,
            target_recall: None,
        }
    }
}

/// One misclassified frame for the error grid.
#[derive(Debug, Clone)]
pub struct ErrorFrame {
    /// The 225×225 gray frame the model saw (`None` for Leddar-only models).
    pub image: Option<Vec<u8>>,
    /// The frame's 16 Leddar distances, metres (`None` = no echo), when the sample has them.
    pub leddar: Option<LeddarDistances>,
    /// Caption: truth, p(positive) and the frame id.
    pub caption: String,
}

/// Everything an evaluation produced.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// One prediction per evaluated frame, in the order of the indices given.
    pub predictions: Vec<Prediction>,
    /// The report.
    pub report: Report,
    /// The warning-policy report, when a policy was given.
    pub policy: Option<PolicyReport>,
    /// The runtime that produced the logits.
    pub runtime: &'static str,
    /// The decision threshold on p(positive) the predictions were made at.
    pub threshold: f64,
    /// The operating point chosen for [`EvalOptions::target_recall`].
    pub operating_point: Option<OperatingPoint>,
    /// Calibration of p(positive) over the evaluated frames.
    pub calibration: Calibration,
    /// The most confidently wrong frames, worst first.
    pub errors: Vec<ErrorFrame>,
}

impl Evaluation {
    /// Mean softmax cross-entropy of the predictions' logits against their truth (f64, stable).
    pub fn mean_cross_entropy(&self) -> f64 {
        let mut sum = 0.0;
        let mut n = 0usize;
        for p in &self.predictions {
            let Some(l) = p.logits else { continue };
            let (a, b) = (f64::from(l[0]), f64::from(l[1]));
            let m = a.max(b);
            let lse = m + ((a - m).exp() + (b - m).exp()).ln();
            sum += lse - if p.truth == Label::Negative { a } else { b };
            n += 1;
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

/// A readable id of a sample: its image path, else `session@timestamp`, else its Leddar line.
pub fn sample_id(ds: &Dataset, s: &Sample) -> String {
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

/// The prediction of one sample from its logits at the decision `threshold` on p(positive).
pub fn predict_sample(ds: &Dataset, s: &Sample, logits: [f32; 2], threshold: f64) -> Prediction {
    let mut p = Prediction::from_logits(s.label, logits, sample_id(ds, s), threshold);
    p.session = s.session.clone();
    p.timestamp_ms = s.timestamp_ms;
    p.tags = s.tags.clone();
    p
}

/// One evaluated batch, as [`run`]'s observer sees it.
#[derive(Debug)]
pub struct BatchDone<'a> {
    /// The model inputs (normalized), `[n,1,225,225]` + `[n,16]`.
    pub batch: &'a Batch,
    /// The sample indices of the batch.
    pub indices: &'a [usize],
    /// Their predictions.
    pub predictions: &'a [Prediction],
    /// Time the source took for the batch (the model alone, not loading).
    pub took: Duration,
}

/// What [`run`]'s observer returns; an error stops the evaluation and is returned by [`run`].
pub type ObserverResult = std::result::Result<(), SourceError>;

/// Evaluate `source` on the samples `indices` of `samples` (made from `ds`), in batches of
/// `opts.batch_size`, reading camera frames from `cache` when given (else decoding them).
/// `on_batch`, when given, sees every batch as it is done (so a caller can stream results),
/// decided at the model's threshold (or [`EvalOptions::threshold`]); with
/// [`EvalOptions::target_recall`] the final predictions are decided again at the threshold
/// chosen over all frames. Only the small per-frame predictions are kept, never the frames.
pub fn run(
    source: &mut dyn LogitsSource,
    ds: &Dataset,
    samples: &[Sample],
    indices: &[usize],
    cache: Option<&FrameCache>,
    opts: &EvalOptions,
    mut on_batch: Option<&mut dyn FnMut(BatchDone<'_>) -> ObserverResult>,
) -> Result<Evaluation> {
    let branches = source.branches();
    let inputs = Inputs {
        camera: branches.uses_camera(),
        leddar: branches.uses_leddar(),
    };
    let loader = Loader::new(ds, samples, cache, source.preprocess(), None, inputs, 0)?;
    let threshold = opts.threshold.unwrap_or_else(|| source.threshold());
    curb_data::contract::check_threshold(threshold).map_err(Error::Invalid)?;
    let bs = opts.batch_size.max(1);
    let mut predictions = Vec::with_capacity(indices.len());
    let mut batch = Batch::new();
    for chunk in indices.chunks(bs) {
        loader.batch_into(chunk, 0, &mut batch)?;
        let t0 = Instant::now();
        let logits = source.logits(&batch).map_err(|cause| Error::Model {
            runtime: source.runtime(),
            cause,
        })?;
        let took = t0.elapsed();
        if logits.len() != chunk.len() {
            return Err(Error::Model {
                runtime: source.runtime(),
                cause: format!("{} logits for {} frames", logits.len(), chunk.len()).into(),
            });
        }
        let start = predictions.len();
        for (&i, l) in chunk.iter().zip(logits) {
            predictions.push(predict_sample(ds, &samples[i], l, threshold));
        }
        if let Some(f) = on_batch.as_deref_mut() {
            f(BatchDone {
                batch: &batch,
                indices: chunk,
                predictions: &predictions[start..],
                took,
            })
            .map_err(Error::Observer)?;
        }
    }
    let (threshold, operating_point) = match opts.target_recall {
        Some(r) => {
            let op = choose_threshold(&predictions, r)?;
            redecide(&mut predictions, op.threshold);
            (op.threshold, Some(op))
        }
        None => (threshold, None),
    };
    // (wrongness, position in `indices`) of every error; frames are loaded for the worst only.
    let mut wrong: Vec<(f32, usize)> = predictions
        .iter()
        .enumerate()
        .filter(|(_, p)| p.predicted != p.truth)
        .map(|(k, p)| {
            let t = if p.truth == Label::Positive { 1.0 } else { 0.0 };
            ((t - p.p_positive).abs(), k)
        })
        .collect();
    wrong.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    wrong.truncate(opts.worst_errors);
    let mut errors = Vec::with_capacity(wrong.len());
    let (mut gray, mut scratch) = (vec![0u8; IMAGE_PIXELS], vec![0u8; IMAGE_PIXELS]);
    for &(_, pos) in &wrong {
        let i = indices[pos];
        let s = &samples[i];
        let p = &predictions[pos];
        let image = if branches.uses_camera() {
            loader.gray_into(i, 0, &mut gray, &mut scratch)?;
            Some(gray.clone())
        } else {
            None
        };
        let leddar = s
            .leddar
            .and_then(|l| ds.leddar.as_ref()?.get(l))
            .map(|r| r.distances);
        errors.push(ErrorFrame {
            image,
            leddar,
            caption: format!("truth {}, p(pos)={:.2}, {}", p.truth, p.p_positive, p.id),
        });
    }
    let report = evaluate(&predictions);
    let calibration = calibration(&predictions, CALIBRATION_BINS);
    let policy = match opts.policy {
        Some(k) => Some(evaluate_policy(&predictions, k, opts.frame_period_ms)?),
        None => None,
    };
    Ok(Evaluation {
        predictions,
        report,
        policy,
        runtime: source.runtime(),
        threshold,
        operating_point,
        calibration,
        errors,
    })
}
