//! From a walker-dataset directory to model batches, through curb-data only: open, pair, split,
//! preprocess (curb-data's one implementation), and assemble `[N,1,225,225]` / `[N,16]` buffers.
use std::path::Path;

use curb_data::contract::RunSplit;
use curb_data::loader::{Inputs, Loader};
use curb_data::{AugmentConfig, Dataset, FrameCache, Label, PairingMode, Sample, Split};

use crate::config::{PairingChoice, TrainConfig};
use crate::error::{Error, Result};
use crate::model::Branches;

/// One batch in the model's layout: curb-data's batch (`images` `[n,1,225,225]`, `leddar`
/// `[n,16]`), with `images` (`leddar`) left empty when the model has no camera (Leddar) branch.
pub use curb_data::loader::Batch;

/// A dataset ready for training and evaluation: samples with their split; camera frames decoded
/// once into curb-data's u8 frame cache on disk (read per batch, never held in memory), Leddar
/// frames preprocessed by curb-data's loader per batch.
#[derive(Debug)]
pub struct Prepared {
    /// The dataset.
    pub ds: Dataset,
    /// The pairing mode used.
    pub mode: PairingMode,
    /// Samples (each with `split` set).
    pub samples: Vec<Sample>,
    /// Indices of train samples.
    pub train: Vec<usize>,
    /// Indices of val samples.
    pub val: Vec<usize>,
    /// The decoded-frame cache (None when the camera is unused).
    cache: Option<FrameCache>,
    /// Whether the model reads Leddar frames.
    uses_leddar: bool,
    /// Preprocessing parameters.
    preprocess: curb_data::Preprocess,
    /// Camera augmentation of training batches (None = off).
    augment: Option<AugmentConfig>,
    /// Seed of the augmentation draws.
    seed: u64,
    /// The pairing and split settings, with the dataset's fingerprint (recorded in checkpoints
    /// and exports so that evaluation selects the same frames).
    pub run_split: RunSplit,
    /// Non-fatal findings (pairing, split, class balance).
    pub warnings: Vec<String>,
}

/// The pairing mode for a config and dataset; single-branch models use only their stream.
pub fn pairing_mode(cfg: &TrainConfig, ds: &Dataset) -> PairingMode {
    match cfg.model.branches {
        Branches::Camera => return PairingMode::CameraOnly,
        Branches::Leddar => return PairingMode::LeddarOnly,
        Branches::Fusion => {}
    }
    match cfg.data.pairing {
        PairingChoice::Auto => curb_data::pairing::default_mode(ds),
        PairingChoice::Synchronized => PairingMode::Synchronized {
            tolerance_ms: cfg.data.tolerance_ms,
        },
        PairingChoice::ByLabel => PairingMode::ByLabel,
        PairingChoice::CameraOnly => PairingMode::CameraOnly,
        PairingChoice::LeddarOnly => PairingMode::LeddarOnly,
    }
}

impl Prepared {
    /// Open `dir`, pair, split, and build (or reuse) the frame cache in `cache_dir` when the
    /// model has a camera branch. `progress(done, total)` reports the cache build.
    pub fn open(
        dir: &Path,
        cfg: &TrainConfig,
        cache_dir: &Path,
        progress: &dyn Fn(usize, usize),
    ) -> Result<Self> {
        let ds = Dataset::open(dir)?;
        Self::from_dataset(ds, cfg, cache_dir, progress)
    }

    /// [`Prepared::open`] on an opened dataset.
    pub fn from_dataset(
        ds: Dataset,
        cfg: &TrainConfig,
        cache_dir: &Path,
        progress: &dyn Fn(usize, usize),
    ) -> Result<Self> {
        let branches = cfg.model.branches;
        curb_data::selection::require_streams(&ds, branches)?;
        let mode = pairing_mode(cfg, &ds);
        let settings = RunSplit {
            pairing: mode,
            // Fusion needs both members; a sample without a partner cannot be used.
            both_streams: branches == Branches::Fusion,
            val_fraction: cfg.data.val_fraction,
            seed: cfg.train.seed,
            dataset: ds.fingerprint(),
        };
        let selection = curb_data::selection::select(&ds, &settings)?;
        let mut warnings = ds.warnings.clone();
        warnings.extend(selection.warnings.iter().cloned());
        let samples = selection.samples;
        let train: Vec<usize> = (0..samples.len())
            .filter(|&i| samples[i].split == Some(Split::Train))
            .collect();
        let val: Vec<usize> = (0..samples.len())
            .filter(|&i| samples[i].split == Some(Split::Val))
            .collect();
        if train.is_empty() {
            return Err(Error::Data(format!(
                "{}: the split left no train frames",
                ds.root.display()
            )));
        }
        if val.is_empty() {
            return Err(Error::Data(format!(
                "{}: the split left no val frames",
                ds.root.display()
            )));
        }
        for label in [Label::Negative, Label::Positive] {
            if !val.iter().any(|&i| samples[i].label == label) {
                warnings.push(format!(
                    "val has no {label} frame: its recall is undefined and the metrics are not meaningful"
                ));
            }
            if !train.iter().any(|&i| samples[i].label == label) {
                warnings.push(format!("train has no {label} frame"));
            }
        }
        warnings.sort();
        warnings.dedup();

        let cache = if branches.uses_camera() {
            Some(FrameCache::open_or_build(&ds, cache_dir, progress)?)
        } else {
            None
        };
        Ok(Prepared {
            ds,
            mode,
            samples,
            train,
            val,
            cache,
            uses_leddar: branches.uses_leddar(),
            preprocess: cfg.preprocess,
            augment: Some(cfg.augment).filter(|a| a.enabled && branches.uses_camera()),
            seed: cfg.train.seed,
            run_split: settings,
            warnings,
        })
    }

    /// Re-draw by-label partners for `epoch` (a no-op for other modes). Val samples keep a
    /// partner from the val pool.
    pub fn redraw(&mut self, seed: u64, epoch: usize) -> Result<()> {
        if self.mode != PairingMode::ByLabel {
            return Ok(());
        }
        let s = seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(epoch as u64 + 1);
        curb_data::pairing::repair_by_label_with(
            &mut self.samples,
            &self.ds,
            s,
            self.run_split.val_fraction,
        )?;
        Ok(())
    }

    /// Whether the model reads camera frames.
    pub fn has_camera(&self) -> bool {
        self.cache.is_some()
    }

    /// Whether the model reads Leddar frames.
    pub fn has_leddar(&self) -> bool {
        self.uses_leddar
    }

    /// The cached (not augmented) gray frame of a sample (225·225 bytes), if it has one.
    pub fn gray(&self, sample: usize) -> Option<Vec<u8>> {
        let c = self.samples.get(sample)?.camera?;
        let mut out = vec![0u8; curb_data::preprocess::IMAGE_PIXELS];
        self.cache.as_ref()?.read_into(c, &mut out).ok()?;
        Some(out)
    }

    /// The decoded-frame cache (None when the model has no camera branch).
    pub fn cache(&self) -> Option<&FrameCache> {
        self.cache.as_ref()
    }

    /// The batches of one pass through curb-data's loader, checked once for the whole pass.
    /// With `train_epoch`, camera frames get that epoch's augmentation draw (when configured);
    /// without, they are used as cached (validation).
    pub fn batches(&self, train_epoch: Option<usize>) -> Result<Batches<'_>> {
        let inputs = Inputs {
            camera: self.has_camera(),
            leddar: self.has_leddar(),
        };
        let loader = Loader::new(
            &self.ds,
            &self.samples,
            self.cache.as_ref(),
            self.preprocess,
            train_epoch.and(self.augment),
            inputs,
            self.seed,
        )?;
        Ok(Batches {
            loader,
            epoch: train_epoch.unwrap_or(0) as u64,
        })
    }
}

/// The batches of one pass (a training epoch or an evaluation); see [`Prepared::batches`].
#[derive(Debug)]
pub struct Batches<'a> {
    loader: Loader<'a>,
    epoch: u64,
}

impl Batches<'_> {
    /// Assemble the batch of `idx` (sample indices) into `out`, reusing its buffers.
    pub fn fill(&self, idx: &[usize], out: &mut Batch) -> Result<()> {
        Ok(self.loader.batch_into(idx, self.epoch, out)?)
    }
}
