//! The training config (`configs/*.toml`): serde with defaults and unknown keys refused, then
//! range checks that name the key, then conversion into burn configs.
//!
//! | `data.dir` | "" | walker-dataset v1 directory; empty = the built-in simulated default | |
//! The defaults are the recommended recipe (`configs/default.toml` states none of its own):
//! FusionNet with BatchNorm, AdamW with a cosine schedule, a moving average of the weights,
//! camera augmentation, and at least `train.min_steps` optimizer steps whatever the dataset's
//! size. The other shipped configs say only what differs.
//!
//! | Key | Default | Purpose | Range |
//! |---|---|---|---|
//! | `data.frames` | 40000 | frames of the simulated default | 20..=1000000 |
//! | `data.sim_seed` | 0 | seed of the simulated default | |
//! | `data.sim_frame_interval_ms` | 500 | time between the simulated default's frames: 100 keeps every frame of a 10 Hz walk, 500 every fifth (more scenes per frame) | 1..=10000 |
//! | `data.sim_variety` | false | the simulated default draws each walk's camera and Leddar unit (`curb_sim::VarietyConfig`): the widest variety, for pre-training | |
//! | `data.sim_mix` | 36000 | simulated frames of the widest variety (each walk its own camera and Leddar unit, `curb_sim::VarietyConfig`) added to the train split of a dataset directory, so that a few walks of one camera do not set what the network knows; val stays the directory's own. 0 = the directory's frames alone; unused on the built-in simulated default | 0 or 20..=1000000 |
//! | `data.sim_mix_per_epoch` | 12000 | of those, the frames each epoch trains on: a fresh draw every epoch (a function of `train.seed` and the epoch), so that a larger pool adds variety without making epochs longer. 0 (or at least `sim_mix`) = all of them every epoch | 0 or 20..=1000000 |
//! | `data.sim_mix_seed` | 2000 | seed of those simulated frames (scenes no default-seeded run trains or tests on) | |
//! | `data.pairing` | auto | `auto`, `synchronized`, `by-label`, `camera-only`, `leddar-only` | |
//! | `data.tolerance_ms` | 50 | synchronized pairing tolerance, ms | 0..=10000 |
//! | `data.val_fraction` | 0.3 | share of sessions (frames) in val when no `split` column | 0.01..=0.9 |
//! | `model.*` | see [`crate::model::FusionNetConfig`], with `batchnorm = true` | architecture | |
//! | `train.epochs` | 20 | epochs (at least; see `min_steps`) | 1..=10000 |
//! | `train.min_steps` | 6000 | more epochs when `epochs` would give fewer optimizer steps (small datasets); 0 = off | 0..=10000000 |
//! | `train.batch_size` | 32 | frames per step | 1..=4096 |
//! | `train.lr` | 1e-3 | peak learning rate (AdamW) | (0, 1] |
//! | `train.weight_decay` | 1e-4 | decoupled weight decay | [0, 1) |
//! | `train.schedule` | cosine | `constant`, `cosine` (to `min_lr`), `step` | |
//! | `train.min_lr` | 2e-5 | cosine floor | [0, lr] |
//! | `train.warmup_steps` | 0 | linear learning-rate warm-up, optimizer steps (fine-tuning) | 0..=1000000 |
//! | `train.step_epochs` | 5 | step schedule: epochs between decays | ≥ 1 |
//! | `train.gamma` | 0.1 | step schedule: decay factor | (0, 1] |
//! | `train.grad_clip` | 5 | clip the gradient norm to this; 0 = off | ≥ 0 |
//! | `train.branch_dropout` | 0 | fusion models: the probability that a training frame's camera features are zeroed before the head, and the same again for its Leddar features (never both), so that each branch must decide alone too; 0 = off | [0, 0.5] |
//! | `train.monitor` | val_accuracy | what makes an epoch the run's `best` and what `patience` watches: `val_loss` (lowest), `val_accuracy` (highest at the decision threshold; ties to the lower val loss), `last` (the last epoch; no patience) | |
//! | `train.patience` | 0 | stop after this many epochs without a gain in `monitor`; 0 = off | |
//! | `train.save_period` | 0 | also keep every N-th epoch's weights as `weights/epoch<E>.ckpt`; 0 = off | |
//! | `train.ema_decay` | 0.999 | validate, keep and export a moving average of the weights (see [`crate::ema`]); 0 = off | [0, 1) |
//! | `train.ema_tau` | 2000 | the average's warm-up, optimizer steps | > 0 |
//! | `train.seed` | 0 | weights, shuffling, pairing, augmentation | |
//! | `train.threads` | 0 | CPU threads; 0 = all cores | 0..=256 |
//! | `train.device` | "cpu" | where burn runs: `cpu`, `wgpu`, `cuda`, `cuda:N` (see [`crate::device`]); a run resumes on any device | compiled into this build |
//! | `train.max_train_batches` | 0 | cap on steps per epoch (quick runs); 0 = all | |
//! | `train.target_recall` | none | choose the decision threshold on the val split that reaches this positive recall; it goes into the checkpoint and the export | (0, 1] |
//! | `train.weights` | "" | start from this checkpoint's weights (fine-tuning a pre-trained model); "" = fresh weights | |
//! | `train.freeze` | [] | parts kept fixed while fine-tuning: `camera`, `leddar`, `head` | |
//! | `preprocess.image.per_frame` | true | standardize each frame by its own mean and std; false = by `mean` and `std` (0.5, 0.5) | |
//! | `preprocess.leddar.input` | ground | `ground`: heights above the pavement at fixed forward distances from the dataset's mounting geometry (`[preprocess.leddar.ground]`, see `curb_data::GroundProfile`); `ranges`: the 16 distances | |
//! | `preprocess.leddar.ground.no_echo_height_m` | none | channels without an echo beyond the farthest echo get this height (e.g. −0.5 m) where their beams would meet a level pavement; none = the farthest echo's height is held | finite |
//! | `preprocess.*` | see [`preprocess::PreprocessSection`] and `curb_data::Preprocess` | image/Leddar normalization, recorded in the model's metadata | |
//! | `augment.*` | see `curb_data::AugmentConfig` (on: ±2° rotation, ±2 % shift, ±3 % zoom, no shear, no mirror, ±20 % brightness/contrast, gamma ±ln 1.3, blur p 0.2; no Leddar offset, noise or lost echoes) | augmentation of training batches | |
//! | `[[curriculum]]` | none | stages: `name`, `epochs`, `include`/`exclude` tag filters | |
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use curb_fs::AtPath;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{Branches, FusionNetConfig};

pub mod preprocess;
pub use preprocess::{LeddarInput, PreprocessSection};

/// Pairing choice in the config (`auto` = curb-data's default for the dataset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PairingChoice {
    /// Synchronized when both streams are timed and share sessions, else by-label.
    #[default]
    Auto,
    /// Same session, nearest timestamp within `data.tolerance_ms`.
    Synchronized,
    /// Random same-label pairing, re-drawn every epoch.
    ByLabel,
    /// Camera frames alone.
    CameraOnly,
    /// Leddar frames alone.
    LeddarOnly,
}

/// `[data]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataSection {
    /// Dataset directory; empty = simulate the built-in default.
    pub dir: String,
    /// Frames of the simulated default dataset.
    pub frames: usize,
    /// Seed of the simulated default dataset.
    pub sim_seed: u64,
    /// Time between consecutive frames of the simulated default's walks, milliseconds (the
    /// simulator's `frame_interval_ms`). Walks are as long in metres whatever the interval, so a
    /// longer interval spreads the same number of frames over more scenes.
    pub sim_frame_interval_ms: u32,
    /// The simulated default draws each walk's camera and Leddar unit (the simulator's variety
    /// switch).
    pub sim_variety: bool,
    /// Simulated frames of the widest variety added to the train split of a dataset directory
    /// (0 = none; unused on the built-in simulated default).
    pub sim_mix: usize,
    /// Of the mixed-in frames, how many each epoch trains on (a fresh draw every epoch; 0 = all
    /// of them every epoch).
    pub sim_mix_per_epoch: usize,
    /// Seed of the mixed-in simulated frames.
    pub sim_mix_seed: u64,
    /// Pairing of camera and Leddar frames.
    pub pairing: PairingChoice,
    /// Synchronized pairing tolerance, milliseconds.
    pub tolerance_ms: i64,
    /// Val share when the dataset has no `split` column.
    pub val_fraction: f64,
}

impl Default for DataSection {
    fn default() -> Self {
        DataSection {
            dir: String::new(),
            frames: 40_000,
            sim_seed: 0,
            sim_frame_interval_ms: 500,
            sim_variety: false,
            sim_mix: 36_000,
            sim_mix_per_epoch: 12_000,
            sim_mix_seed: 2000,
            pairing: PairingChoice::Auto,
            tolerance_ms: 50,
            val_fraction: 0.3,
        }
    }
}

/// `[model]`: the TOML face of [`FusionNetConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelSection {
    /// `fusion`, `camera` or `leddar`.
    pub branches: Branches,
    /// Conv output channels.
    pub conv_channels: Vec<usize>,
    /// BatchNorm after each conv.
    pub batchnorm: bool,
    /// Leddar branch widths.
    pub ann_widths: Vec<usize>,
    /// Head hidden widths.
    pub head_widths: Vec<usize>,
}

impl Default for ModelSection {
    fn default() -> Self {
        let c = FusionNetConfig::new();
        ModelSection {
            branches: c.branches,
            conv_channels: c.conv_channels,
            // The recipe: BatchNorm (the burn config's own default stays the paper's net).
            batchnorm: true,
            ann_widths: c.ann_widths,
            head_widths: c.head_widths,
        }
    }
}

impl ModelSection {
    /// The burn config.
    pub fn to_burn(&self) -> FusionNetConfig {
        FusionNetConfig::new()
            .with_branches(self.branches)
            .with_conv_channels(self.conv_channels.clone())
            .with_batchnorm(self.batchnorm)
            .with_ann_widths(self.ann_widths.clone())
            .with_head_widths(self.head_widths.clone())
    }
}

/// Learning-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// `lr` throughout.
    #[default]
    Constant,
    /// Cosine from `lr` to `min_lr` over all steps.
    Cosine,
    /// `lr · gamma^(epoch / step_epochs)`.
    Step,
}

/// `[train]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSection {
    /// Epochs.
    pub epochs: usize,
    /// Frames per optimizer step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Schedule.
    pub schedule: Schedule,
    /// Cosine floor.
    pub min_lr: f64,
    /// Step schedule period, epochs.
    pub step_epochs: usize,
    /// Step schedule factor.
    pub gamma: f64,
    /// Gradient-norm clip (0 = off).
    pub grad_clip: f64,
    /// Fusion models: probability that a training frame's camera features are zeroed before
    /// the head, and the same again for its Leddar features (never both); 0 = off.
    pub branch_dropout: f64,
    /// What makes an epoch the run's `best` (and what `patience` watches).
    pub monitor: Monitor,
    /// Early-stopping patience in epochs (0 = off).
    pub patience: usize,
    /// Keep every N-th epoch's weights as `weights/epoch<E>.ckpt` (0 = off).
    pub save_period: usize,
    /// Decay of the weight average that is validated, kept and exported (0 = off).
    pub ema_decay: f64,
    /// Warm-up of the weight average, optimizer steps.
    pub ema_tau: f64,
    /// Seed of weights, shuffling, pairing, augmentation.
    pub seed: u64,
    /// CPU threads (0 = all cores).
    pub threads: usize,
    /// Where burn runs (`cpu`, `wgpu`, `cuda[:N]`).
    pub device: crate::DeviceChoice,
    /// Cap on optimizer steps per epoch (0 = all batches).
    pub max_train_batches: usize,
    /// Train more epochs when `epochs` would give fewer optimizer steps than this (0 = off).
    pub min_steps: u64,
    /// Linear learning-rate warm-up, optimizer steps (0 = off).
    pub warmup_steps: u64,
    /// Choose the decision threshold on the val split that reaches this positive recall.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_recall: Option<f64>,
    /// Start from this checkpoint's weights ("" = fresh weights).
    pub weights: String,
    /// Parts of the network kept fixed: `camera`, `leddar`, `head`.
    pub freeze: Vec<Part>,
}

/// The validation figure that chooses the run's `best` epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Monitor {
    /// The lowest val loss (mean cross-entropy).
    #[serde(rename = "val_loss")]
    ValLoss,
    /// The highest val accuracy at the epoch's decision threshold; ties go to the lower val loss.
    #[default]
    #[serde(rename = "val_accuracy")]
    ValAccuracy,
    /// The last epoch (the end of the schedule), whatever its val figures.
    #[serde(rename = "last")]
    Last,
}

impl Monitor {
    /// Whether an epoch with these val figures beats the best so far (`progress`).
    pub fn improves(self, progress: &crate::checkpoint::Progress, loss: f64, acc: f64) -> bool {
        let lower_loss = progress.best_val_loss.is_none_or(|b| loss < b);
        match self {
            Monitor::ValLoss => lower_loss,
            Monitor::ValAccuracy => match progress.best_val_acc {
                None => true,
                Some(b) => acc > b || (acc == b && lower_loss),
            },
            Monitor::Last => true,
        }
    }

    /// The best epoch's figure so far (`None` before the first validation).
    pub fn best(self, progress: &crate::checkpoint::Progress) -> Option<f64> {
        match self {
            Monitor::ValLoss => progress.best_val_loss,
            Monitor::ValAccuracy | Monitor::Last => progress.best_val_acc,
        }
    }

    /// How a run reports the epoch it kept, e.g. `best epoch 7 by val accuracy`.
    pub fn kept_epoch(self, epoch: usize) -> String {
        match self {
            Monitor::Last => format!("kept epoch {epoch}, the last"),
            m => format!("best epoch {epoch} by {}", m.describe()),
        }
    }

    /// The figure's name in messages.
    pub fn describe(self) -> &'static str {
        match self {
            Monitor::ValLoss => "val loss",
            Monitor::ValAccuracy => "val accuracy",
            Monitor::Last => "the last epoch",
        }
    }
}

/// A part of FusionNet that fine-tuning can keep fixed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// The convolutions (and their BatchNorms).
    Camera,
    /// The Leddar branch's layers.
    Leddar,
    /// The fully connected head.
    Head,
}

impl Default for TrainSection {
    fn default() -> Self {
        TrainSection {
            epochs: 20,
            batch_size: 32,
            lr: 1e-3,
            weight_decay: 1e-4,
            schedule: Schedule::Cosine,
            min_lr: 2e-5,
            step_epochs: 5,
            gamma: 0.1,
            grad_clip: 5.0,
            branch_dropout: 0.0,
            monitor: Monitor::ValAccuracy,
            patience: 0,
            save_period: 0,
            ema_decay: 0.999,
            ema_tau: 2000.0,
            seed: 0,
            threads: 0,
            device: crate::DeviceChoice::Cpu,
            max_train_batches: 0,
            min_steps: 6000,
            warmup_steps: 0,
            target_recall: None,
            weights: String::new(),
            freeze: Vec::new(),
        }
    }
}

/// One curriculum stage: train on the frames matching the tag filter for `epochs` epochs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Stage {
    /// Stage name (recorded in results.csv's `stage` column).
    pub name: String,
    /// Epochs of this stage (≥ 1).
    pub epochs: usize,
    /// Keep only frames whose tag `k` has one of the values (all entries must match).
    pub include: BTreeMap<String, Vec<String>>,
    /// Drop frames whose tag `k` has one of the values.
    pub exclude: BTreeMap<String, Vec<String>>,
}

impl Stage {
    /// Whether a frame with `tags` belongs to the stage.
    pub fn accepts(&self, tags: &curb_data::Tags) -> bool {
        let has = |k: &String, vs: &Vec<String>| tags.get(k).is_some_and(|v| vs.contains(v));
        self.include.iter().all(|(k, vs)| has(k, vs))
            && !self.exclude.iter().any(|(k, vs)| has(k, vs))
    }
}

/// The whole training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// `[data]`.
    pub data: DataSection,
    /// `[model]`.
    pub model: ModelSection,
    /// `[train]`.
    pub train: TrainSection,
    /// `[preprocess]` (what a model records is [`PreprocessSection::resolve`]).
    pub preprocess: PreprocessSection,
    /// `[augment]`: camera augmentation of training batches (curb-data's; never Leddar).
    pub augment: curb_data::AugmentConfig,
    /// `[[curriculum]]` stages; empty = all frames every epoch. When given, their epochs must
    /// sum to `train.epochs`.
    pub curriculum: Vec<Stage>,
}

fn cfg_err(key: &str, message: impl Into<String>) -> Error {
    curb_config::ConfigError::new(key, message).into()
}

impl TrainConfig {
    /// Parse TOML text; `origin` names the file in errors. Unknown keys, wrong types and values
    /// out of range ([`TrainConfig::check`]) are refused, naming the file, the line and the key.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let src = curb_config::Source::new(origin, text);
        let cfg: TrainConfig = src.parse()?;
        cfg.check().map_err(|e| match e {
            Error::Config(e) => Error::Config(src.locate(e)),
            other => other,
        })?;
        Ok(cfg)
    }

    /// Read and parse a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).at(path)?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The resolved config as TOML (what `config.toml` in the run directory holds; a ground
    /// profile's parameters are written out even where they were left to their defaults).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(&self.resolved())
            .map_err(|e| Error::Internal(format!("config to TOML: {e}")))
    }

    /// The same config with `[preprocess]` as it resolves (a ground profile left to its
    /// defaults stated), so that equal preprocessing reads the same in TOML and in diffs.
    fn resolved(&self) -> TrainConfig {
        TrainConfig {
            preprocess: self.preprocess.resolve().into(),
            ..self.clone()
        }
    }

    /// Range checks; the error names the dotted key.
    pub fn check(&self) -> Result<()> {
        let d = &self.data;
        if !(20..=1_000_000).contains(&d.frames) {
            return Err(cfg_err(
                "data.frames",
                format!("must be in 20..=1000000, got {}", d.frames),
            ));
        }
        if d.sim_mix != 0 && !(20..=1_000_000).contains(&d.sim_mix) {
            return Err(cfg_err(
                "data.sim_mix",
                format!("must be 0 or in 20..=1000000, got {}", d.sim_mix),
            ));
        }
        if d.sim_mix_per_epoch != 0 && !(20..=1_000_000).contains(&d.sim_mix_per_epoch) {
            return Err(cfg_err(
                "data.sim_mix_per_epoch",
                format!("must be 0 or in 20..=1000000, got {}", d.sim_mix_per_epoch),
            ));
        }
        if !(1..=10_000).contains(&d.sim_frame_interval_ms) {
            return Err(cfg_err(
                "data.sim_frame_interval_ms",
                format!("must be in 1..=10000, got {}", d.sim_frame_interval_ms),
            ));
        }
        if !(0..=10_000).contains(&d.tolerance_ms) {
            return Err(cfg_err(
                "data.tolerance_ms",
                format!("must be in 0..=10000, got {}", d.tolerance_ms),
            ));
        }
        if !(d.val_fraction >= 0.01 && d.val_fraction <= 0.9) {
            return Err(cfg_err(
                "data.val_fraction",
                format!("must be in [0.01, 0.9], got {}", d.val_fraction),
            ));
        }
        self.model.to_burn().check()?;
        let t = &self.train;
        if !(1..=10_000).contains(&t.epochs) {
            return Err(cfg_err(
                "train.epochs",
                format!("must be in 1..=10000, got {}", t.epochs),
            ));
        }
        if !(1..=4096).contains(&t.batch_size) {
            return Err(cfg_err(
                "train.batch_size",
                format!("must be in 1..=4096, got {}", t.batch_size),
            ));
        }
        if !(t.lr > 0.0 && t.lr <= 1.0) {
            return Err(cfg_err(
                "train.lr",
                format!("must be in (0, 1], got {}", t.lr),
            ));
        }
        if !(t.weight_decay >= 0.0 && t.weight_decay < 1.0) {
            return Err(cfg_err(
                "train.weight_decay",
                format!("must be in [0, 1), got {}", t.weight_decay),
            ));
        }
        if !(t.min_lr >= 0.0 && t.min_lr <= t.lr) {
            return Err(cfg_err(
                "train.min_lr",
                format!("must be in [0, train.lr = {}], got {}", t.lr, t.min_lr),
            ));
        }
        if t.step_epochs == 0 {
            return Err(cfg_err("train.step_epochs", "must be ≥ 1"));
        }
        if !(t.gamma > 0.0 && t.gamma <= 1.0) {
            return Err(cfg_err(
                "train.gamma",
                format!("must be in (0, 1], got {}", t.gamma),
            ));
        }
        if !(t.branch_dropout >= 0.0 && t.branch_dropout <= 0.5) {
            return Err(cfg_err(
                "train.branch_dropout",
                format!("must be in [0, 0.5] (0 = off), got {}", t.branch_dropout),
            ));
        }
        if !(t.grad_clip >= 0.0 && t.grad_clip.is_finite()) {
            return Err(cfg_err(
                "train.grad_clip",
                format!("must be ≥ 0 (0 = off), got {}", t.grad_clip),
            ));
        }
        if !(t.ema_decay >= 0.0 && t.ema_decay < 1.0) {
            return Err(cfg_err(
                "train.ema_decay",
                format!("must be in [0, 1) (0 = off), got {}", t.ema_decay),
            ));
        }
        if !(t.ema_tau > 0.0 && t.ema_tau.is_finite()) {
            return Err(cfg_err(
                "train.ema_tau",
                format!("must be > 0 (optimizer steps), got {}", t.ema_tau),
            ));
        }
        if t.min_steps > 10_000_000 {
            return Err(cfg_err(
                "train.min_steps",
                format!("must be in 0..=10000000, got {}", t.min_steps),
            ));
        }
        if t.warmup_steps > 1_000_000 {
            return Err(cfg_err(
                "train.warmup_steps",
                format!("must be in 0..=1000000, got {}", t.warmup_steps),
            ));
        }
        if let Some(r) = t.target_recall
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(cfg_err(
                "train.target_recall",
                format!("must be in (0, 1], got {r}"),
            ));
        }
        if t.patience > 0 && t.monitor == Monitor::Last {
            return Err(cfg_err(
                "train.patience",
                "watches a val figure, and `train.monitor = \"last\"` keeps the last epoch \
                 whatever its figures: set patience = 0 or monitor another figure",
            ));
        }
        if t.threads > 256 {
            return Err(cfg_err(
                "train.threads",
                format!("must be in 0..=256, got {}", t.threads),
            ));
        }
        if let Err(m) = t.device.check_compiled_in() {
            return Err(cfg_err(
                "train.device",
                format!("{m}, or choose another with `--device`"),
            ));
        }
        if let Err((key, m)) = self.preprocess.check() {
            return Err(cfg_err(&key, m));
        }
        if let Err((key, m)) = self.augment.check_field() {
            return Err(cfg_err(&key, m));
        }
        if !self.curriculum.is_empty() {
            for (i, s) in self.curriculum.iter().enumerate() {
                if s.epochs == 0 {
                    return Err(cfg_err(&format!("curriculum[{i}].epochs"), "must be ≥ 1"));
                }
            }
            let sum: usize = self.curriculum.iter().map(|s| s.epochs).sum();
            if sum != t.epochs {
                return Err(cfg_err(
                    "curriculum",
                    format!("stage epochs sum to {sum} but train.epochs is {}", t.epochs),
                ));
            }
        }
        Ok(())
    }

    /// The curriculum stage of 0-based `epoch` (`None` without a curriculum).
    pub fn stage(&self, epoch: usize) -> Option<&Stage> {
        let mut end = 0;
        for s in &self.curriculum {
            end += s.epochs;
            if epoch < end {
                return Some(s);
            }
        }
        None
    }

    /// Scale `train.epochs` up so that a train split of `train_samples` samples gets at least
    /// `train.min_steps` optimizer steps (not without a curriculum or a step cap, whose epochs
    /// are the user's). Returns a note saying so when it changed the epochs.
    pub fn scale_to(&mut self, train_samples: usize) -> Option<String> {
        let t = &mut self.train;
        if t.min_steps == 0 || !self.curriculum.is_empty() || t.max_train_batches > 0 {
            return None;
        }
        let spe = train_samples.div_ceil(t.batch_size.max(1)).max(1) as u64;
        let needed = t.min_steps.div_ceil(spe).min(10_000) as usize;
        (needed > t.epochs).then(|| {
            let note = format!(
                "{} epochs of {spe} steps would be {} optimizer steps; training {needed} epochs \
                 for train.min_steps = {}",
                t.epochs,
                spe * t.epochs as u64,
                t.min_steps
            );
            t.epochs = needed;
            note
        })
    }

    /// Learning rate at optimizer `step` (0-based) of `epoch` (0-based), given the steps per
    /// epoch: the schedule, times the linear warm-up over the first `train.warmup_steps`. Pure
    /// function of its inputs, so a resumed run follows the same curve.
    pub fn lr_at(&self, epoch: usize, step: u64, steps_per_epoch: u64) -> f64 {
        let t = &self.train;
        let warm = if t.warmup_steps > 0 {
            ((step + 1) as f64 / t.warmup_steps as f64).min(1.0)
        } else {
            1.0
        };
        warm * self.schedule_lr(epoch, step, steps_per_epoch)
    }

    fn schedule_lr(&self, epoch: usize, step: u64, steps_per_epoch: u64) -> f64 {
        let t = &self.train;
        match t.schedule {
            Schedule::Constant => t.lr,
            Schedule::Step => t.lr * t.gamma.powi((epoch / t.step_epochs) as i32),
            Schedule::Cosine => {
                let total = (steps_per_epoch * t.epochs as u64).max(1) as f64;
                let p = (step as f64 / total).min(1.0);
                t.min_lr + 0.5 * (t.lr - t.min_lr) * (1.0 + (std::f64::consts::PI * p).cos())
            }
        }
    }

    /// The dataset directory, if one is configured.
    pub fn data_dir(&self) -> Option<PathBuf> {
        (!self.data.dir.is_empty()).then(|| PathBuf::from(&self.data.dir))
    }

    /// The built-in simulated dataset the run trains on when no directory is configured.
    pub fn builtin_data(&self) -> SimData {
        SimData {
            frames: self.data.frames,
            seed: self.data.sim_seed,
            interval_ms: self.data.sim_frame_interval_ms,
            variety: self.data.sim_variety,
        }
    }

    /// The simulated frames mixed into a dataset directory's train split (`data.sim_mix`), if
    /// any: none on the built-in default, which is simulated already.
    pub fn mixed_data(&self) -> Option<SimData> {
        (self.data_dir().is_some() && self.data.sim_mix > 0).then_some(SimData {
            frames: self.data.sim_mix,
            seed: self.data.sim_mix_seed,
            interval_ms: self.data.sim_frame_interval_ms,
            variety: true,
        })
    }
}

/// A simulated dataset that a run uses: what the simulator makes it from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimData {
    /// Frames.
    pub frames: usize,
    /// Simulator seed.
    pub seed: u64,
    /// Time between frames of a walk, milliseconds.
    pub interval_ms: u32,
    /// Each walk draws its own camera and Leddar unit (the simulator's variety switch).
    pub variety: bool,
}

/// Flatten a TOML value into `dotted.key = value` pairs (for config diffs).
fn flatten(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

/// The keys whose values differ between two configs, as `key: a → b` lines.
pub fn diff(a: &TrainConfig, b: &TrainConfig) -> Vec<String> {
    let to_map = |c: &TrainConfig| {
        let mut m = BTreeMap::new();
        if let Ok(v) = toml::Value::try_from(c.resolved()) {
            flatten("", &v, &mut m);
        }
        m
    };
    let (ma, mb) = (to_map(a), to_map(b));
    let mut keys: Vec<&String> = ma.keys().chain(mb.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| ma.get(*k) != mb.get(*k))
        .map(|k| {
            format!(
                "{k}: {} → {}",
                ma.get(k).map_or("(unset)", |s| s.as_str()),
                mb.get(k).map_or("(unset)", |s| s.as_str())
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_monitor_ranks_epochs_by_its_figure_and_breaks_accuracy_ties_by_loss() {
        let none = crate::checkpoint::Progress::default();
        let best = crate::checkpoint::Progress {
            best_val_loss: Some(0.30),
            best_val_acc: Some(0.90),
            best_epoch: 3,
            ..none
        };
        for m in [Monitor::ValLoss, Monitor::ValAccuracy, Monitor::Last] {
            assert!(
                m.improves(&none, 9.0, 0.0),
                "{m:?}: the first epoch is the best"
            );
        }
        // Lower loss, lower accuracy: the loss monitor takes it, the accuracy monitor does not.
        assert!(Monitor::ValLoss.improves(&best, 0.20, 0.85));
        assert!(!Monitor::ValAccuracy.improves(&best, 0.20, 0.85));
        // Higher loss, higher accuracy: the other way round.
        assert!(!Monitor::ValLoss.improves(&best, 0.40, 0.95));
        assert!(Monitor::ValAccuracy.improves(&best, 0.40, 0.95));
        // Equal accuracy: the lower loss wins, an equal one does not.
        assert!(Monitor::ValAccuracy.improves(&best, 0.25, 0.90));
        assert!(!Monitor::ValAccuracy.improves(&best, 0.30, 0.90));
        assert!(!Monitor::ValAccuracy.improves(&best, 0.35, 0.90));
        // The last epoch is kept however it scores.
        assert!(Monitor::Last.improves(&best, 0.50, 0.80));
        let last: TrainConfig =
            toml::from_str("[train]\nmonitor = \"last\"\n").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(last.train.monitor, Monitor::Last);
        assert!(last.check().is_ok());
        let mut watched = last.clone();
        watched.train.patience = 3;
        assert!(
            watched
                .check()
                .is_err_and(|e| e.to_string().contains("train.patience")),
            "patience has nothing to watch when the last epoch is kept"
        );
        let parsed: TrainConfig =
            toml::from_str("[train]\nmonitor = \"val_accuracy\"\nsave_period = 2\n")
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(parsed.train.monitor, Monitor::ValAccuracy);
        assert_eq!(parsed.train.save_period, 2);
        let bad = toml::from_str::<TrainConfig>("[train]\nmonitor = \"val_f1\"\n");
        assert!(
            bad.is_err_and(|e| e.to_string().contains("val_accuracy")),
            "an unknown monitor is refused naming the known ones"
        );
    }

    #[test]
    fn shipped_configs_load_and_check() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut seen = 0;
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let p = e.path();
            // sim*.toml are simulator configs (curb-sim checks them).
            let is_sim = p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("sim"));
            if p.extension().is_some_and(|x| x == "toml") && !is_sim {
                let c = TrainConfig::load(&p);
                assert!(c.is_ok(), "{}: {:?}", p.display(), c.err());
                seen += 1;
            }
        }
        assert!(seen >= 3, "default, quick and paper configs");
        assert!(TrainConfig::load(&dir.join("default.toml")).is_ok());
    }

    #[test]
    fn the_shipped_finetune_config_takes_the_shipped_pretrained_weights() {
        // Fine-tuning refuses a checkpoint whose architecture or preprocessing differs from the
        // config's: configs/finetune.toml must accept what configs/pretrain.toml trains.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let load = |name: &str| match TrainConfig::load(&dir.join(name)) {
            Ok(c) => c,
            Err(e) => panic!("{name}: {e}"),
        };
        let (pre, fine) = (load("pretrain.toml"), load("finetune.toml"));
        assert_eq!(pre.model, fine.model);
        assert_eq!(pre.preprocess, fine.preprocess);
        assert_eq!(pre.augment, fine.augment, "the same camera augmentation");
        assert!(pre.preprocess.resolve().image.per_frame && pre.augment.gamma > 0.0);
        assert!(fine.train.lr < pre.train.lr && fine.train.warmup_steps > 0);
    }

    fn key_of(r: Result<TrainConfig>) -> String {
        match r {
            Err(Error::Config(e)) => format!("{} | {}", e.key(), e.message()),
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn defaults_roundtrip_through_toml() -> Result<()> {
        let c = TrainConfig::default();
        c.check()?;
        let back = TrainConfig::from_toml_str(&c.to_toml()?, "x")?;
        // The written config states the ground profile the defaults leave implicit.
        assert_eq!(back, c.resolved());
        assert_eq!(back.to_toml()?, c.to_toml()?);
        Ok(())
    }

    #[test]
    fn unknown_key_wrong_type_and_range_name_the_key() {
        let k = key_of(TrainConfig::from_toml_str("[train]\nlrr = 0.1\n", "f.toml"));
        assert!(k.contains("train.lrr"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[train]\nlr = \"big\"\n",
            "f.toml",
        ));
        assert!(k.starts_with("train.lr | invalid type"), "{k}");
        // Every error, a wrong type or a value out of range, names the file and the line.
        for text in [
            "[train]\nlr = \"big\"\n",
            "# run\n[train]\nepochs = 3\nlr = 5.0\n",
        ] {
            let e = TrainConfig::from_toml_str(text, "f.toml")
                .unwrap_err()
                .to_string();
            let line = text.lines().position(|l| l.starts_with("lr")).unwrap() + 1;
            assert!(
                e.starts_with(&format!("f.toml:{line}: key `train.lr`: ")),
                "{e}"
            );
        }
        let e = TrainConfig::from_toml_str("[[curriculum]]\nname = \"a\"\nepochs = 0\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:3: key `curriculum[0].epochs`"), "{e}");
        let k = key_of(TrainConfig::from_toml_str("[train]\nlr = 5.0\n", "f.toml"));
        assert!(k.starts_with("train.lr"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[train]\nbatch_size = 0\n",
            "f.toml",
        ));
        assert!(k.starts_with("train.batch_size"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[train]\nema_decay = 1.0\n",
            "f",
        ));
        assert!(k.starts_with("train.ema_decay"), "{k}");
        let k = key_of(TrainConfig::from_toml_str("[train]\nema_tau = 0.0\n", "f"));
        assert!(k.starts_with("train.ema_tau"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[data]\nsim_frame_interval_ms = 0\n",
            "f.toml",
        ));
        assert!(k.starts_with("data.sim_frame_interval_ms"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[model]\nbranches = \"radar\"\n",
            "f.toml",
        ));
        assert!(k.contains("radar"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[model]\nann_widths = []\n",
            "f.toml",
        ));
        assert!(k.starts_with("model.ann_widths"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[augment]\nrotation_deg = 200.0\n",
            "f.toml",
        ));
        assert_eq!(
            k, "augment.rotation_deg | must be in [0, 180], got 200",
            "{k}"
        );
    }

    #[test]
    fn curriculum_must_cover_the_epochs() {
        let t = "[train]\nepochs = 3\n[[curriculum]]\nname = \"easy\"\nepochs = 1\n";
        let k = key_of(TrainConfig::from_toml_str(t, "f"));
        assert!(k.starts_with("curriculum"), "{k}");
        let t = "[train]\nepochs = 3\n[[curriculum]]\nname = \"easy\"\nepochs = 1\n\
                 [curriculum.include]\nweather = [\"dry\"]\n\
                 [[curriculum]]\nname = \"all\"\nepochs = 2\n";
        let c = TrainConfig::from_toml_str(t, "f").unwrap();
        assert_eq!(c.stage(0).map(|s| s.name.as_str()), Some("easy"));
        assert_eq!(c.stage(2).map(|s| s.name.as_str()), Some("all"));
        let mut tags = curb_data::Tags::new();
        tags.insert("weather".into(), "rain".into());
        assert!(c.stage(0).is_some_and(|s| !s.accepts(&tags)));
        assert!(c.stage(1).is_some_and(|s| s.accepts(&tags)));
    }

    #[test]
    fn schedules_follow_their_formulas() {
        let mut c = TrainConfig::default();
        c.train.lr = 1.0;
        c.train.min_lr = 0.0;
        c.train.epochs = 4;
        c.train.schedule = Schedule::Constant;
        assert_eq!(c.lr_at(3, 7, 2), 1.0);
        c.train.schedule = Schedule::Cosine;
        assert!((c.lr_at(0, 0, 2) - 1.0).abs() < 1e-12);
        assert!((c.lr_at(2, 4, 2) - 0.5).abs() < 1e-12);
        assert!(c.lr_at(3, 8, 2).abs() < 1e-12);
        c.train.schedule = Schedule::Step;
        c.train.step_epochs = 2;
        c.train.gamma = 0.5;
        assert_eq!(c.lr_at(1, 0, 1), 1.0);
        assert_eq!(c.lr_at(2, 0, 1), 0.5);
        // Warm-up: linear over the first steps, then the schedule.
        c.train.warmup_steps = 4;
        assert_eq!(c.lr_at(0, 0, 1), 0.25);
        assert_eq!(c.lr_at(0, 1, 1), 0.5);
        assert_eq!(c.lr_at(2, 9, 1), 0.5);
    }

    #[test]
    fn small_datasets_get_the_minimum_steps() {
        let mut c = TrainConfig::default();
        // 1 120 train samples (a 1 600-frame dataset at 30 % val): 35 steps an epoch.
        let note = c.scale_to(1120);
        assert_eq!(c.train.epochs, 172, "{note:?}");
        assert!(note.is_some_and(|n| n.contains("172 epochs")));
        // The default dataset's 28 000 samples already give 17 500 steps in 20 epochs.
        let mut c = TrainConfig::default();
        assert_eq!(c.scale_to(28_000), None);
        assert_eq!(c.train.epochs, 20);
        // Scaling is idempotent (a resumed run resolves the same epochs).
        let mut c = TrainConfig::default();
        c.scale_to(1120);
        assert_eq!(c.scale_to(1120), None);
        // Off with min_steps = 0 or a step cap.
        let mut c = TrainConfig::default();
        c.train.min_steps = 0;
        assert_eq!(c.scale_to(10), None);
        let mut c = TrainConfig::default();
        c.train.max_train_batches = 3;
        assert_eq!(c.scale_to(10), None);
    }

    #[test]
    fn the_defaults_are_the_shipped_recipe() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let d = TrainConfig::load(&dir.join("default.toml")).unwrap();
        assert_eq!(d, TrainConfig::default());
        let d = TrainConfig::default();
        assert!(d.model.batchnorm && d.augment.enabled && d.train.ema_decay > 0.0);
        assert_eq!(d.train.schedule, Schedule::Cosine);
        let k = key_of(TrainConfig::from_toml_str(
            "[train]\ntarget_recall = 1.5\n",
            "f",
        ));
        assert!(k.starts_with("train.target_recall"), "{k}");
        let k = key_of(TrainConfig::from_toml_str(
            "[train]\nweights = \"w\"\nfreeze = [\"wheels\"]\n",
            "f.toml",
        ));
        assert!(k.contains("train.freeze") && k.contains("wheels"), "{k}");
    }

    #[test]
    fn diff_names_changed_keys() {
        let a = TrainConfig::default();
        let mut b = a.clone();
        b.train.lr = 0.01;
        b.model.branches = Branches::Camera;
        let d = diff(&a, &b);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(d.iter().any(|l| l.starts_with("train.lr")));
        assert!(d.iter().any(|l| l.starts_with("model.branches")));
    }
}
