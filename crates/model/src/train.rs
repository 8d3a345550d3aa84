//! The training loop: AdamW (decoupled weight decay), softmax cross-entropy, constant / cosine /
//! step learning rate, optional per-tensor gradient-norm clipping, the best epoch and early
//! stopping by `train.monitor` (val loss or val accuracy), curriculum stages, NaN guard, an
//! optional moving average of the weights ([`crate::ema`]: then validation, `best` and the export
//! use the average), and the run directory (`config.toml`, `results.csv`, plots,
//! `weights/{last,best}.ckpt`, every `train.save_period`-th epoch's `weights/epoch<E>.ckpt`,
//! `metrics.json`).
//!
//! Determinism: the weights come from `device.seed(seed)`; the epoch's shuffle, by-label pairing
//! draw and stage filter are pure functions of (seed, epoch), so a run resumed from
//! `weights/last.ckpt` (model, average, optimizer, progress) follows the uninterrupted run
//! exactly.
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Bytes;
use curb_data::{Branches, Label, Preprocess};
use curb_fs::AtPath;
use curb_report::Report;
use curb_report::eval::{self, EvalOptions, Evaluation, LogitsSource, SourceError};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, Checkpoint, Header, Progress};
use crate::config::TrainConfig;
use crate::data::{Batch, Prepared};
use crate::ema::Ema;
use crate::error::{Error, Result};
use crate::model::{FusionNet, IMAGE_SIZE, N_CHANNELS};

/// Frames per forward pass during validation.
const VAL_CHUNK: usize = 64;
/// The header line of results.csv.
pub const RESULTS_HEADER: &str = "epoch,time_s,stage,train_loss,train_acc,val_loss,val_acc,val_precision_pos,val_recall_pos,val_f1_pos,val_precision_neg,val_recall_neg,val_f1_neg,lr";

/// One row of results.csv.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// 1-based epoch.
    pub epoch: usize,
    /// Wall time since the run started (summed over resumed sessions), seconds.
    pub time_s: f64,
    /// Curriculum stage name (`all` without a curriculum).
    pub stage: String,
    /// Mean train loss of the epoch.
    pub train_loss: f64,
    /// Train accuracy of the epoch (running, with the weights of each step).
    pub train_acc: f64,
    /// Val loss.
    pub val_loss: f64,
    /// Val accuracy.
    pub val_acc: f64,
    /// Val precision of `positive`.
    pub val_precision_pos: Option<f64>,
    /// Val recall of `positive`.
    pub val_recall_pos: Option<f64>,
    /// Val F1 of `positive`.
    pub val_f1_pos: Option<f64>,
    /// Val precision of `negative`.
    pub val_precision_neg: Option<f64>,
    /// Val recall of `negative`.
    pub val_recall_neg: Option<f64>,
    /// Val F1 of `negative`.
    pub val_f1_neg: Option<f64>,
    /// Learning rate at the epoch's last step.
    pub lr: f64,
}

impl EpochRow {
    /// The CSV line (no newline); an undefined metric (a class absent from val) is an empty cell.
    pub fn to_csv(&self) -> String {
        let m = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x:.6}"));
        format!(
            "{},{:.3},{},{:.6},{:.6},{:.6},{:.6},{},{},{},{},{},{},{:.6e}",
            self.epoch,
            self.time_s,
            self.stage,
            self.train_loss,
            self.train_acc,
            self.val_loss,
            self.val_acc,
            m(self.val_precision_pos),
            m(self.val_recall_pos),
            m(self.val_f1_pos),
            m(self.val_precision_neg),
            m(self.val_recall_neg),
            m(self.val_f1_neg),
            self.lr
        )
    }
}

/// What the training loop reports while it runs (the CLI draws a bar or prints lines).
pub trait Observer {
    /// An epoch starts with `steps` optimizer steps.
    fn epoch_start(&mut self, _epoch: usize, _epochs: usize, _steps: usize) {}
    /// `done` steps of the epoch are finished; `loss` is the running mean.
    fn step(&mut self, _done: usize, _loss: f64) {}
    /// The epoch ended (after validation and checkpointing).
    fn epoch_end(&mut self, _row: &EpochRow, _best: bool) {}
    /// A note for the user (warnings, early stop, resume).
    fn note(&mut self, _msg: &str) {}
}

/// An observer that prints nothing.
pub struct Silent;
impl Observer for Silent {}

/// Extra checkpoint state kept in the `last`/`best` header's `run_config` sibling fields.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct History {
    rows: Vec<EpochRow>,
}

/// The result of a training run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The run directory.
    pub run_dir: PathBuf,
    /// All results.csv rows.
    pub rows: Vec<EpochRow>,
    /// Epoch of the best monitored val figure (`train.monitor`).
    pub best_epoch: usize,
    /// Val report of the best epoch.
    pub best_report: Option<Report>,
    /// Whether early stopping ended the run.
    pub early_stopped: bool,
}

/// Paths inside a run directory.
#[derive(Debug, Clone)]
pub struct RunPaths {
    /// The run directory.
    pub dir: PathBuf,
}

impl RunPaths {
    /// `weights/last.ckpt`.
    pub fn last(&self) -> PathBuf {
        self.dir.join("weights").join("last.ckpt")
    }
    /// `weights/best.ckpt`.
    pub fn best(&self) -> PathBuf {
        self.dir.join("weights").join("best.ckpt")
    }
    /// `weights/epoch<E>.ckpt`: epoch `epoch`'s (1-based) weights kept by `train.save_period`.
    pub fn epoch(&self, epoch: usize) -> PathBuf {
        self.dir.join("weights").join(format!("epoch{epoch}.ckpt"))
    }
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.toml")
    }
    /// `results.csv`.
    pub fn results(&self) -> PathBuf {
        self.dir.join("results.csv")
    }
}

/// Pick the run directory `project/name` (`exp`, `exp2`, … when `name` is taken and not
/// `exist_ok`).
pub fn next_run_dir(project: &Path, name: &str, exist_ok: bool) -> PathBuf {
    let first = project.join(name);
    if exist_ok || !first.exists() {
        return first;
    }
    (2..)
        .map(|i| project.join(format!("{name}{i}")))
        .find(|p| !p.exists())
        .unwrap_or(first)
}

/// The most recently modified run under `project` that has a `weights/last.ckpt`.
pub fn latest_run(project: &Path) -> Option<PathBuf> {
    let rd = std::fs::read_dir(project).ok()?;
    rd.filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.join("weights").join("last.ckpt").is_file())
        .max_by_key(|p| {
            std::fs::metadata(p.join("weights").join("last.ckpt"))
                .and_then(|m| m.modified())
                .ok()
        })
}

/// Set the size of rayon's global pool (burn-flex's threads); 0 = all cores. Only the first call
/// in a process takes effect.
pub fn set_threads(threads: usize) {
    let mut b = rayon::ThreadPoolBuilder::new();
    if threads > 0 {
        b = b.num_threads(threads);
    }
    let _ = b.build_global();
}

fn epoch_rng(seed: u64, epoch: usize, salt: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ salt ^ (epoch as u64 + 1).wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// The optimizer a config asks for.
pub fn optimizer(cfg: &TrainConfig) -> ModuleOptimizer {
    let mut c = AdamWConfig::new()
        .with_weight_decay(cfg.train.weight_decay as f32)
        .with_epsilon(1e-8);
    if cfg.train.grad_clip > 0.0 {
        c = c.with_grad_clipping(Some(burn::grad_clipping::GradientClippingConfig::Norm(
            cfg.train.grad_clip as f32,
        )));
    }
    c.init()
}

/// Tensors of a batch on `device`.
pub fn batch_tensors(
    b: &Batch,
    device: &Device,
) -> (Option<Tensor<4>>, Option<Tensor<2>>, Tensor<1, Int>) {
    let img = (!b.images.is_empty()).then(|| {
        Tensor::<4>::from_data(
            TensorData::new(b.images.clone(), [b.n, 1, IMAGE_SIZE, IMAGE_SIZE]),
            device,
        )
    });
    let led = (!b.leddar.is_empty()).then(|| {
        Tensor::<2>::from_data(TensorData::new(b.leddar.clone(), [b.n, N_CHANNELS]), device)
    });
    let labels: Vec<i64> = b.labels.iter().map(|&l| l as i64).collect();
    let y = Tensor::<1, Int>::from_data(TensorData::new(labels.clone(), [labels.len()]), device);
    (img, led, y)
}

fn to_vec_f32(t: Tensor<2>) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Internal(format!("reading a tensor: {e:?}")))
}

/// Per-frame keep factors `(camera, Leddar)` of one batch of `n` frames under branch dropout
/// `p`: a frame's camera features are dropped (0) with probability `p`, else its Leddar
/// features with probability `p`, else both are kept (1); never both dropped.
pub fn branch_keep(rng: &mut ChaCha8Rng, n: usize, p: f64) -> (Vec<f32>, Vec<f32>) {
    let (mut cam, mut led) = (vec![1.0f32; n], vec![1.0f32; n]);
    for (c, l) in cam.iter_mut().zip(&mut led) {
        let u: f64 = rng.random();
        if u < p {
            *c = 0.0;
        } else if u < 2.0 * p {
            *l = 0.0;
        }
    }
    (cam, led)
}

/// One optimizer step: returns the updated model, the batch's mean loss and correct count.
/// `keep` are the batch's branch-dropout factors (see [`branch_keep`]); `None` keeps both
/// branches of every frame.
pub fn train_step(
    model: FusionNet,
    optim: &mut ModuleOptimizer,
    batch: &Batch,
    lr: f64,
    device: &Device,
    keep: Option<(Vec<f32>, Vec<f32>)>,
) -> Result<(FusionNet, f32, usize)> {
    let (img, led, y) = batch_tensors(batch, device);
    let keep = keep.map(|(c, l)| {
        let n = c.len();
        (
            Tensor::<2>::from_data(TensorData::new(c, [n, 1]), device),
            Tensor::<2>::from_data(TensorData::new(l, [n, 1]), device),
        )
    });
    let logits = model.forward_masked(img, led, keep);
    let loss = CrossEntropyLossConfig::new()
        .init(device)
        .forward(logits.clone(), y);
    let loss_v: f32 = loss
        .clone()
        .into_data()
        .try_into_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .unwrap_or(f32::NAN);
    if !loss_v.is_finite() {
        return Ok((model, loss_v, 0));
    }
    let pred = to_vec_f32(logits.detach())?;
    let correct = pred
        .chunks_exact(2)
        .zip(&batch.labels)
        .filter(|(l, y)| usize::from(l[1] > l[0]) == **y)
        .count();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let model = optim.step(lr, model, grads);
    Ok((model, loss_v, correct))
}

/// A validation-mode network as a [`LogitsSource`] (on the plain device): training's
/// validation goes through the one evaluation path like `val` does.
pub struct ValSource<'a> {
    /// The network, in validation mode.
    pub model: &'a FusionNet,
    /// The device it runs on.
    pub device: &'a Device,
    /// Its branches.
    pub branches: Branches,
    /// The preprocessing it is trained with.
    pub preprocess: Preprocess,
    /// The decision threshold on p(positive).
    pub threshold: f64,
}

impl LogitsSource for ValSource<'_> {
    fn branches(&self) -> Branches {
        self.branches
    }
    fn preprocess(&self) -> Preprocess {
        self.preprocess
    }
    fn logits(&mut self, batch: &Batch) -> std::result::Result<Vec<[f32; 2]>, SourceError> {
        let (img, led, _) = batch_tensors(batch, self.device);
        let v = to_vec_f32(self.model.forward(img, led))?;
        Ok(v.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }
    fn runtime(&self) -> &'static str {
        "burn"
    }
    fn threshold(&self) -> f64 {
        self.threshold
    }
}

/// Evaluate a validation-mode `model` on the samples `idx` of `data` (the dataset's own, frames
/// from its cache), deciding at the default threshold, or at the threshold that reaches
/// `target_recall` on these frames.
pub fn evaluate_prepared(
    model: &FusionNet,
    data: &Prepared,
    idx: &[usize],
    preprocess: Preprocess,
    device: &Device,
    target_recall: Option<f64>,
) -> Result<Evaluation> {
    let mut src = ValSource {
        model,
        device,
        branches: model.branches(),
        preprocess,
        threshold: curb_data::contract::DEFAULT_THRESHOLD,
    };
    let opts = EvalOptions {
        batch_size: VAL_CHUNK,
        target_recall,
        ..EvalOptions::default()
    };
    Ok(eval::run(
        &mut src,
        &data.ds,
        &data.samples[..data.own_samples()],
        idx,
        data.cache(),
        &opts,
        None,
    )?)
}

/// Where a run starts: the network (autodiff), its average, the optimizer, the progress and the
/// epochs so far.
struct Start {
    model: FusionNet,
    ema: Option<FusionNet>,
    optim: ModuleOptimizer,
    progress: Progress,
    history: History,
}

/// Continue the run in `paths` from its `weights/last.ckpt`; its config must equal `cfg`.
fn resume_from(
    cfg: &TrainConfig,
    cfg_text: &str,
    paths: &RunPaths,
    device: &Device,
    plain: &Device,
    obs: &mut dyn Observer,
) -> Result<Start> {
    let run_dir = paths.dir.as_path();
    let ck = Checkpoint::read(&paths.last())?;
    if ck.header.run_config != cfg_text {
        let mut old: TrainConfig =
            toml::from_str(&ck.header.run_config).map_err(|e| Error::Resume {
                run: run_dir.to_path_buf(),
                message: format!("its checkpoint config does not parse: {e}"),
            })?;
        // What the weights were trained with is the checkpoint's preprocessing, whatever the
        // defaults now make of its config text (checked below).
        old.preprocess = ck.header.preprocess.into();
        // Where a run trains, and which epochs it keeps besides `best` and `last`, are not part
        // of its recipe: it resumes on any device and thread count, with any save period.
        let free = ["train.device:", "train.threads:", "train.save_period:"];
        let d: Vec<String> = crate::config::diff(&old, cfg)
            .into_iter()
            .filter(|k| !free.iter().any(|f| k.starts_with(f)))
            .collect();
        if !d.is_empty() {
            return Err(Error::Resume {
                run: run_dir.to_path_buf(),
                message: format!(
                    "the config differs from the run's (run → given):\n  {}",
                    d.join("\n  ")
                ),
            });
        }
    }
    // The checkpoint says what the run was trained with; a config whose keys the defaults read
    // otherwise must state them, or the run would go on with other inputs.
    if let Some(d) = preprocess_diff(&ck.header.preprocess, cfg) {
        return Err(Error::Resume {
            run: run_dir.to_path_buf(),
            message: format!(
                "its weights were trained with other preprocessing than the config gives \
                 (checkpoint → config): {d}; set those keys to the checkpoint's values in \
                 the run's config.toml or the --config file (e.g. `[preprocess.image] \
                 per_frame = false`, `[preprocess.leddar] input = \"ranges\"`)"
            ),
        });
    }
    // With a weight average, `model` holds the average and `train_model` the optimizer's
    // weights; without one, `model` is both.
    let averaged = cfg.train.ema_decay > 0.0;
    let train_section = if averaged { "train_model" } else { "model" };
    let model = ck.load_section(train_section, &paths.last(), device)?;
    let ema = if averaged {
        Some(ck.load_model(&paths.last(), plain)?)
    } else {
        None
    };
    let optim_bytes = ck.section("optimizer").ok_or_else(|| Error::Checkpoint {
        path: paths.last(),
        message: "no optimizer section (not a `last` checkpoint?)".into(),
    })?;
    let optim = optimizer(cfg)
        .from_bytes(Bytes::from_bytes_vec(optim_bytes.to_vec()))
        .map_err(|e| Error::Checkpoint {
            path: paths.last(),
            message: format!("optimizer section: {e}"),
        })?;
    let history: History = ck
        .section("history")
        .map(serde_json::from_slice)
        .transpose()
        .map_err(|e| Error::Checkpoint {
            path: paths.last(),
            message: format!("history section: {e}"),
        })?
        .unwrap_or_default();
    obs.note(&format!(
        "resuming {} from epoch {} (step {})",
        run_dir.display(),
        ck.header.progress.epoch,
        ck.header.progress.step
    ));
    Ok(Start {
        model,
        ema,
        optim,
        progress: with_best_accuracy(ck.header.progress, &history.rows),
        history,
    })
}

/// `progress` with the best epoch's val accuracy taken from the history where the checkpoint
/// (of an older version) kept its val loss alone.
fn with_best_accuracy(mut progress: Progress, rows: &[EpochRow]) -> Progress {
    if progress.best_val_acc.is_none() && progress.best_epoch > 0 {
        progress.best_val_acc = rows
            .iter()
            .find(|r| r.epoch == progress.best_epoch)
            .map(|r| r.val_acc);
    }
    progress
}

/// The weights of the checkpoint at `path` (its `model` section: for a run with a weight average,
/// the average) as the start of a fine-tuning run. Its architecture and preprocessing must be
/// the config's, or the error names what differs.
fn pretrained(
    path: &Path,
    cfg: &TrainConfig,
    net_cfg: &crate::model::FusionNetConfig,
    device: &Device,
) -> Result<FusionNet> {
    let file = checkpoint::resolve(path);
    let ck = Checkpoint::read(&file)?;
    let refuse = |what: String| Error::Checkpoint {
        path: file.clone(),
        message: format!(
            "train.weights: the checkpoint's {what}; fine-tuning needs the same (set the \
             config's [model] / [preprocess] to the checkpoint's)"
        ),
    };
    if &ck.header.model != net_cfg {
        return Err(refuse(format!(
            "architecture is {}, the config's is {}",
            ck.header.model.summary(),
            net_cfg.summary()
        )));
    }
    if let Some(d) = preprocess_diff(&ck.header.preprocess, cfg) {
        return Err(refuse(format!(
            "preprocessing differs from the config's (checkpoint → config): {d}"
        )));
    }
    ck.load_model(&file, device)
}

/// The `[preprocess]` keys where a checkpoint's preprocessing differs from the config's
/// (`key: checkpoint → config`, `; `-joined), `None` when they are the same.
fn preprocess_diff(theirs: &Preprocess, cfg: &TrainConfig) -> Option<String> {
    (*theirs != cfg.preprocess.resolve()).then(|| {
        let theirs = TrainConfig {
            preprocess: (*theirs).into(),
            ..cfg.clone()
        };
        crate::config::diff(&theirs, cfg).join("; ")
    })
}

/// Keep the parts named in `train.freeze` fixed: their parameters take no gradient, so the
/// optimizer leaves them as they are (BatchNorm's running statistics still follow the new data).
fn freeze(mut model: FusionNet, parts: &[crate::config::Part]) -> FusionNet {
    use crate::config::Part;
    for part in parts {
        match part {
            Part::Camera => model.camera = model.camera.map(|c| c.no_grad()),
            Part::Leddar => model.leddar = model.leddar.map(|l| l.no_grad()),
            Part::Head => model.head = model.head.into_iter().map(|l| l.no_grad()).collect(),
        }
    }
    model
}

/// Start a new run in `paths`: its directory and `config.toml`, seeded fresh weights (or the
/// pre-trained `train.weights`).
fn start_fresh(
    cfg: &TrainConfig,
    cfg_text: &str,
    paths: &RunPaths,
    net_cfg: &crate::model::FusionNetConfig,
    device: &Device,
) -> Result<Start> {
    // The weights first: a checkpoint that does not fit leaves no run directory behind.
    let model = match cfg.train.weights.as_str() {
        "" => fresh_weights(net_cfg, cfg.train.seed, device)?,
        w => pretrained(Path::new(w), cfg, net_cfg, device)?,
    };
    let run_dir = paths.dir.as_path();
    std::fs::create_dir_all(run_dir.join("weights")).at(run_dir.join("weights"))?;
    curb_data::write::write_atomic(&paths.config(), cfg_text.as_bytes())?;
    let ema = (cfg.train.ema_decay > 0.0).then(|| model.valid());
    Ok(Start {
        model,
        ema,
        optim: optimizer(cfg),
        progress: Progress::default(),
        history: History::default(),
    })
}

/// Fresh weights from `seed`, drawn on burn-flex and then placed on `device`: one seed gives the
/// same initial weights on every device (a GPU backend's own generator would draw others).
fn fresh_weights(
    net_cfg: &crate::model::FusionNetConfig,
    seed: u64,
    device: &Device,
) -> Result<FusionNet> {
    if crate::device::is_flex(device) {
        device.seed(seed);
        return Ok(net_cfg.init(device));
    }
    let cpu = Device::flex().autodiff();
    cpu.seed(seed);
    let bytes = checkpoint::model_bytes(&net_cfg.init(&cpu))?;
    checkpoint::load_record_into(net_cfg.init(device), &bytes, Path::new("(fresh weights)"))
}

/// What every step of a run reads: the config, the run's paths and devices, and the header
/// fields its checkpoints share.
struct Ctx<'a> {
    cfg: &'a TrainConfig,
    cfg_text: String,
    net_cfg: crate::model::FusionNetConfig,
    paths: RunPaths,
    run_id: String,
    run_split: Option<curb_data::RunSplit>,
    /// The autodiff device the optimizer steps run on.
    device: Device,
    /// The plain device validation and the average run on.
    plain: Device,
}

impl Ctx<'_> {
    /// The checkpoint header at `progress`, with the run's decision threshold.
    fn header(&self, progress: Progress, decision_threshold: f64) -> Header {
        Header {
            format: "curbfuse-checkpoint".into(),
            writer_version: env!("CARGO_PKG_VERSION").into(),
            model: self.net_cfg.clone(),
            preprocess: self.cfg.preprocess.resolve(),
            preprocess_version: curb_data::preprocess::PREPROCESS_VERSION,
            run_config: self.cfg_text.clone(),
            run_id: self.run_id.clone(),
            progress,
            run_split: self.run_split.clone(),
            decision_threshold,
            sections: vec![],
        }
    }
}

/// The state the epochs carry on: the network (autodiff), its moving average, the optimizer,
/// the progress and the epochs so far.
struct Run {
    model: FusionNet,
    ema: Option<Ema>,
    optim: ModuleOptimizer,
    progress: Progress,
    history: History,
}

/// Mean loss and accuracy of one epoch's optimizer steps, and the learning rate of its last.
struct EpochFit {
    loss: f64,
    acc: f64,
    lr: f64,
}

/// Refuse a `train.freeze` without pre-trained weights, or one that leaves nothing to train.
fn check_freeze(cfg: &TrainConfig, b: Branches) -> Result<()> {
    use crate::config::Part;
    if !cfg.train.freeze.is_empty() && cfg.train.weights.is_empty() {
        return Err(curb_config::ConfigError::new(
            "train.freeze",
            "freezing needs pre-trained weights (train.weights or --weights)",
        )
        .into());
    }
    let trainable = [
        (Part::Camera, b.uses_camera()),
        (Part::Leddar, b.uses_leddar()),
        (Part::Head, true),
    ];
    if !trainable
        .iter()
        .any(|(p, present)| *present && !cfg.train.freeze.contains(p))
    {
        return Err(curb_config::ConfigError::new(
            "train.freeze",
            format!("freezes every part of a {b} model: nothing would train"),
        )
        .into());
    }
    Ok(())
}

/// Tell the observer what a fresh fine-tuning run starts from and whether an average is kept.
fn announce(cfg: &TrainConfig, run: &Run, obs: &mut dyn Observer) {
    if !cfg.train.weights.is_empty() && run.progress.step == 0 {
        let frozen = if cfg.train.freeze.is_empty() {
            String::new()
        } else {
            let parts: Vec<String> = cfg
                .train
                .freeze
                .iter()
                .map(|p| format!("{p:?}").to_lowercase())
                .collect();
            format!(" with {} frozen", parts.join(", "))
        };
        obs.note(&format!("fine-tuning from {}{frozen}", cfg.train.weights));
    }
    if run.ema.is_some() {
        obs.note(&format!(
            "validating, keeping and exporting a moving average of the weights (decay {}, \
             warm-up {} steps)",
            cfg.train.ema_decay, cfg.train.ema_tau
        ));
    }
}

/// The optimizer steps of epoch `epoch` (0-based): the stage's train frames shuffled by
/// (seed, epoch), in batches of `train.batch_size`, at most `train.max_train_batches` of them.
fn fit_epoch(
    ctx: &Ctx<'_>,
    mut run: Run,
    data: &mut Prepared,
    epoch: usize,
    batch: &mut Batch,
    obs: &mut dyn Observer,
) -> Result<(Run, EpochFit)> {
    let cfg = ctx.cfg;
    let bs = cfg.train.batch_size;
    data.redraw(cfg.train.seed, epoch)?;
    let stage = cfg.stage(epoch);
    let mut order: Vec<usize> = data
        .epoch_train(cfg.train.seed, epoch)
        .into_iter()
        .filter(|&i| stage.is_none_or(|s| s.accepts(&data.samples[i].tags)))
        .collect();
    if order.is_empty() {
        return Err(Error::Data(format!(
            "curriculum stage `{}` matches no train frame",
            stage.map_or("", |s| s.name.as_str())
        )));
    }
    order.shuffle(&mut epoch_rng(cfg.train.seed, epoch, 0x5348_5546));
    let mut steps = order.len().div_ceil(bs);
    if cfg.train.max_train_batches > 0 {
        steps = steps.min(cfg.train.max_train_batches);
    }
    // The schedule's steps per epoch: that of the epoch's whole train set, so stages do not
    // bend it.
    let mut spe = data.epoch_train_len().div_ceil(bs) as u64;
    if cfg.train.max_train_batches > 0 {
        spe = spe.min(cfg.train.max_train_batches as u64);
    }
    obs.epoch_start(epoch + 1, cfg.train.epochs, steps);
    let (mut loss_sum, mut correct, mut seen) = (0.0f64, 0usize, 0usize);
    let mut lr = 0.0;
    let batches = data.batches(Some(epoch))?;
    let dropout = cfg.train.branch_dropout;
    let mut drop = (dropout > 0.0 && run.model.branches() == Branches::Fusion)
        .then(|| epoch_rng(cfg.train.seed, epoch, 0x4252_4450));
    for (k, chunk) in order.chunks(bs).take(steps).enumerate() {
        lr = cfg.lr_at(epoch, run.progress.step, spe);
        batches.fill(chunk, batch)?;
        let keep = drop.as_mut().map(|rng| branch_keep(rng, batch.n, dropout));
        let (m, loss, ok) = train_step(run.model, &mut run.optim, batch, lr, &ctx.device, keep)?;
        run.model = m;
        if !loss.is_finite() {
            return Err(Error::NonFinite {
                value: loss,
                epoch: epoch + 1,
                step: run.progress.step,
                kept: ctx.paths.last(),
            });
        }
        run.progress.step += 1;
        if let Some(e) = run.ema.as_mut() {
            e.update(&run.model, run.progress.step)?;
        }
        loss_sum += loss as f64 * batch.n as f64;
        correct += ok;
        seen += batch.n;
        obs.step(k + 1, loss_sum / seen as f64);
    }
    let fit = EpochFit {
        loss: loss_sum / seen.max(1) as f64,
        acc: correct as f64 / seen.max(1) as f64,
        lr,
    };
    Ok((run, fit))
}

/// Validate the epoch's weights (the average when there is one, BatchNorm's running
/// statistics) on the val split: the validation-mode model and its evaluation.
fn validate(
    ctx: &Ctx<'_>,
    run: &Run,
    data: &Prepared,
    epoch: usize,
) -> Result<(FusionNet, Evaluation)> {
    let vm = run
        .ema
        .as_ref()
        .map_or_else(|| run.model.valid(), |e| e.model.clone());
    let ev = evaluate_prepared(
        &vm,
        data,
        &data.val,
        ctx.cfg.preprocess.resolve(),
        &ctx.plain,
        ctx.cfg.train.target_recall,
    )?;
    let val_loss = ev.mean_cross_entropy();
    if !val_loss.is_finite() {
        return Err(Error::NonFinite {
            value: val_loss as f32,
            epoch: epoch + 1,
            step: run.progress.step,
            kept: ctx.paths.last(),
        });
    }
    Ok((vm, ev))
}

/// The results.csv row of epoch `epoch` (0-based).
fn epoch_row(
    ctx: &Ctx<'_>,
    epoch: usize,
    time_s: f64,
    fit: &EpochFit,
    ev: &Evaluation,
) -> EpochRow {
    let report = &ev.report;
    let pos = report.class(Label::Positive);
    let neg = report.class(Label::Negative);
    EpochRow {
        epoch: epoch + 1,
        time_s,
        stage: ctx
            .cfg
            .stage(epoch)
            .map_or_else(|| "all".to_string(), |s| s.name.clone()),
        train_loss: fit.loss,
        train_acc: fit.acc,
        val_loss: ev.mean_cross_entropy(),
        val_acc: report.accuracy,
        val_precision_pos: pos.precision,
        val_recall_pos: pos.recall,
        val_f1_pos: pos.f1,
        val_precision_neg: neg.precision,
        val_recall_neg: neg.recall,
        val_f1_neg: neg.f1,
        lr: fit.lr,
    }
}

/// Write the epoch's checkpoints: `best` (with metrics.json and the plots) when it improved,
/// then `last` (the validated weights, the optimizer's weights when an average is kept, the
/// optimizer and the history), then results.csv. `last` is written after `best`, so a `last`
/// always has its `best` on disk.
fn save_epoch(
    ctx: &Ctx<'_>,
    run: &Run,
    vm: &FusionNet,
    ev: &Evaluation,
    improved: bool,
) -> Result<()> {
    let model_bytes = checkpoint::model_bytes(vm)?;
    let hist_bytes =
        serde_json::to_vec(&run.history).map_err(|e| Error::Internal(format!("history: {e}")))?;
    let weights_only = || Checkpoint {
        header: ctx.header(run.progress, ev.threshold),
        sections: vec![("model".into(), model_bytes.clone())],
    };
    if improved {
        weights_only().write(&ctx.paths.best())?;
        write_best_artifacts(&ctx.paths.dir, ev, run.progress.epoch)?;
    }
    let period = ctx.cfg.train.save_period;
    if period > 0 && run.progress.epoch.is_multiple_of(period) {
        weights_only().write(&ctx.paths.epoch(run.progress.epoch))?;
    }
    let optim_bytes = run
        .optim
        .into_bytes()
        .map_err(|e| Error::Internal(format!("serializing the optimizer: {e}")))?;
    let mut sections = vec![("model".into(), model_bytes)];
    if run.ema.is_some() {
        sections.push(("train_model".into(), checkpoint::model_bytes(&run.model)?));
    }
    sections.push(("optimizer".into(), optim_bytes.to_vec()));
    sections.push(("history".into(), hist_bytes));
    Checkpoint {
        header: ctx.header(run.progress, ev.threshold),
        sections,
    }
    .write(&ctx.paths.last())?;
    write_results(&ctx.paths.dir, &run.history.rows)
}

/// Train according to `cfg` into `run_dir`. With `resume`, continue from its
/// `weights/last.ckpt` (whose config must equal `cfg`; the caller checks and reports diffs).
pub fn train(
    cfg: &TrainConfig,
    data: &mut Prepared,
    run_dir: &Path,
    resume: bool,
    obs: &mut dyn Observer,
) -> Result<Outcome> {
    let plain = crate::device::open(cfg.train.device)?;
    let ctx = Ctx {
        cfg,
        cfg_text: cfg.to_toml()?,
        net_cfg: cfg.model.to_burn(),
        paths: RunPaths {
            dir: run_dir.to_path_buf(),
        },
        run_id: run_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        run_split: Some(data.run_split.clone()),
        device: plain.clone().autodiff(),
        plain,
    };
    ctx.net_cfg.check()?;
    check_freeze(cfg, ctx.net_cfg.branches)?;

    let start = if resume {
        resume_from(cfg, &ctx.cfg_text, &ctx.paths, &ctx.device, &ctx.plain, obs)?
    } else {
        start_fresh(cfg, &ctx.cfg_text, &ctx.paths, &ctx.net_cfg, &ctx.device)?
    };
    start
        .model
        .check_inputs(data.has_camera(), data.has_leddar())?;
    let mut run = Run {
        model: freeze(start.model, &cfg.train.freeze),
        ema: start
            .ema
            .map(|m| Ema::new(m, cfg.train.ema_decay, cfg.train.ema_tau)),
        optim: start.optim,
        progress: start.progress,
        history: start.history,
    };
    announce(cfg, &run, obs);

    let time_base = run.history.rows.last().map_or(0.0, |r| r.time_s);
    let started = Instant::now();
    let mut best_report: Option<Report> = None;
    let mut early_stopped = false;
    let mut batch = Batch::default();
    for epoch in run.progress.epoch..cfg.train.epochs {
        let (r, fit) = fit_epoch(&ctx, run, data, epoch, &mut batch, obs)?;
        run = r;
        let (vm, ev) = validate(&ctx, &run, data, epoch)?;
        let row = epoch_row(
            &ctx,
            epoch,
            time_base + started.elapsed().as_secs_f64(),
            &fit,
            &ev,
        );
        run.history.rows.push(row.clone());
        let p = &mut run.progress;
        p.epoch = epoch + 1;
        let improved = cfg.train.monitor.improves(p, row.val_loss, row.val_acc);
        if improved {
            p.best_val_loss = Some(row.val_loss);
            p.best_val_acc = Some(row.val_acc);
            p.best_epoch = epoch + 1;
            p.epochs_without_improvement = 0;
        } else {
            p.epochs_without_improvement += 1;
        }
        save_epoch(&ctx, &run, &vm, &ev, improved)?;
        if improved {
            best_report = Some(ev.report);
        }
        obs.epoch_end(&row, improved);

        let p = &run.progress;
        if cfg.train.patience > 0 && p.epochs_without_improvement >= cfg.train.patience {
            obs.note(&format!(
                "early stop: {} has not improved for {} epochs (best {:.5} at epoch {})",
                cfg.train.monitor.describe(),
                p.epochs_without_improvement,
                cfg.train.monitor.best(p).unwrap_or(f64::NAN),
                p.best_epoch
            ));
            early_stopped = true;
            break;
        }
    }
    if best_report.is_none() && ctx.paths.best().is_file() {
        best_report = read_metrics(run_dir);
    }
    Ok(Outcome {
        run_dir: run_dir.to_path_buf(),
        rows: run.history.rows,
        best_epoch: run.progress.best_epoch,
        best_report,
        early_stopped,
    })
}

fn read_metrics(run_dir: &Path) -> Option<Report> {
    let text = std::fs::read_to_string(run_dir.join("metrics.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Write results.csv (header + rows) and results.png.
pub fn write_results(run_dir: &Path, rows: &[EpochRow]) -> Result<()> {
    let mut s = String::from(RESULTS_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_csv());
        s.push('\n');
    }
    curb_data::write::write_atomic(&run_dir.join("results.csv"), s.as_bytes())?;
    use curb_report::plots::{Curve, plot_curves};
    let curve = |name: &str, f: &dyn Fn(&EpochRow) -> f64| Curve {
        name: name.to_string(),
        points: rows.iter().map(|r| (r.epoch as f64, f(r))).collect(),
    };
    plot_curves(
        &run_dir.join("results.png"),
        &[
            (
                "loss",
                vec![
                    curve("train", &|r| r.train_loss),
                    curve("val", &|r| r.val_loss),
                ],
            ),
            (
                "accuracy",
                vec![
                    curve("train", &|r| r.train_acc),
                    curve("val", &|r| r.val_acc),
                ],
            ),
        ],
    )?;
    Ok(())
}

/// metrics.json (`{"epoch", …Report, "threshold", "calibration", "operating_point"}`),
/// confusion_matrix.png, val_errors.png, pr_curve.png and reliability.png of an epoch.
pub fn write_best_artifacts(run_dir: &Path, ev: &Evaluation, epoch: usize) -> Result<()> {
    let mut v = serde_json::to_value(&ev.report)
        .map_err(|e| Error::Internal(format!("metrics.json: {e}")))?;
    if let Some(o) = v.as_object_mut() {
        o.insert("epoch".into(), serde_json::Value::from(epoch));
        o.insert("threshold".into(), serde_json::Value::from(ev.threshold));
        o.insert(
            "calibration".into(),
            serde_json::to_value(&ev.calibration)
                .map_err(|e| Error::Internal(format!("metrics.json: {e}")))?,
        );
        if let Some(op) = &ev.operating_point {
            o.insert(
                "operating_point".into(),
                serde_json::to_value(op)
                    .map_err(|e| Error::Internal(format!("metrics.json: {e}")))?,
            );
        }
    }
    let text = serde_json::to_string_pretty(&v)
        .map_err(|e| Error::Internal(format!("metrics.json: {e}")))?;
    curb_data::write::write_atomic(&run_dir.join("metrics.json"), text.as_bytes())?;
    curb_report::plots::plot_confusion(&run_dir.join("confusion_matrix.png"), &ev.report)?;
    curb_report::plots::plot_errors(&run_dir.join("val_errors.png"), &ev.errors)?;
    curb_report::plots::plot_operating(
        &run_dir.join("pr_curve.png"),
        &run_dir.join("reliability.png"),
        ev,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Monitor;

    #[test]
    fn branch_dropout_drops_one_branch_at_its_rate_and_never_both() {
        let mut rng = epoch_rng(5, 0, 1);
        let n = 20_000;
        let (cam, led) = branch_keep(&mut rng, n, 0.2);
        assert_eq!((cam.len(), led.len()), (n, n));
        assert!(cam.iter().chain(&led).all(|&k| k == 0.0 || k == 1.0));
        assert!(
            cam.iter().zip(&led).all(|(c, l)| c + l >= 1.0),
            "never both"
        );
        let dropped = |v: &[f32]| v.iter().filter(|&&k| k == 0.0).count() as f64 / n as f64;
        // 20 000 draws: the rate's standard error is 0.003.
        assert!(
            (dropped(&cam) - 0.2).abs() < 0.015,
            "camera {}",
            dropped(&cam)
        );
        assert!(
            (dropped(&led) - 0.2).abs() < 0.015,
            "Leddar {}",
            dropped(&led)
        );
        let (cam, led) = branch_keep(&mut rng, 100, 0.0);
        assert!(cam.iter().chain(&led).all(|&k| k == 1.0));
        // The same seed and epoch give the same factors (a resumed run draws them again).
        let a = branch_keep(&mut epoch_rng(5, 3, 1), 64, 0.3);
        let b = branch_keep(&mut epoch_rng(5, 3, 1), 64, 0.3);
        assert_eq!(a, b);
    }

    fn row(epoch: usize, val_loss: f64, val_acc: f64) -> EpochRow {
        EpochRow {
            epoch,
            time_s: 0.0,
            stage: "all".into(),
            train_loss: 0.0,
            train_acc: 0.0,
            val_loss,
            val_acc,
            val_precision_pos: None,
            val_recall_pos: None,
            val_f1_pos: None,
            val_precision_neg: None,
            val_recall_neg: None,
            val_f1_neg: None,
            lr: 0.0,
        }
    }

    #[test]
    fn an_older_checkpoints_best_accuracy_comes_from_its_history() {
        let rows = [row(1, 0.5, 0.80), row(2, 0.3, 0.85), row(3, 0.4, 0.90)];
        let old = Progress {
            epoch: 3,
            best_val_loss: Some(0.3),
            best_epoch: 2,
            ..Progress::default()
        };
        let p = with_best_accuracy(old, &rows);
        assert_eq!(p.best_val_acc, Some(0.85));
        assert_eq!(
            Progress {
                best_val_acc: None,
                ..p
            },
            old
        );
        // A recorded accuracy stays; before the first epoch there is none to take.
        let kept = Progress {
            best_val_acc: Some(0.7),
            ..old
        };
        assert_eq!(with_best_accuracy(kept, &rows), kept);
        assert_eq!(
            with_best_accuracy(Progress::default(), &rows),
            Progress::default()
        );
        // Epoch 3 then beats it by accuracy despite its higher loss.
        assert!(Monitor::ValAccuracy.improves(&p, 0.4, 0.90));
        assert!(!Monitor::ValLoss.improves(&p, 0.4, 0.90));
    }
}
