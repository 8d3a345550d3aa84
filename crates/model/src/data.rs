//! From a walker-dataset directory to model batches, through curb-data only: open, pair, split,
//! preprocess (curb-data's one implementation), and assemble `[N,1,225,225]` / `[N,16]` buffers.
use std::path::Path;

use curb_data::contract::RunSplit;
use curb_data::loader::{Inputs, Loader};
use curb_data::{AugmentConfig, Dataset, FrameCache, Label, PairingMode, Sample, Split};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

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
    /// Samples (each with `split` set): the dataset's, then any mixed-in simulated ones
    /// (see [`Prepared::mix_in`]).
    pub samples: Vec<Sample>,
    /// Indices of train samples (the mixed-in ones among them).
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
    /// Simulated frames added to the train split (None = the dataset's frames alone).
    mix: Option<Mix>,
}

/// Simulated frames added to the train split: their dataset and frame cache; their samples are
/// `samples[start..]` of the [`Prepared`], with indices into this dataset.
#[derive(Debug)]
struct Mix {
    ds: Dataset,
    cache: Option<FrameCache>,
    start: usize,
    /// Mixed samples each epoch trains on (0, or at least their number: every one of them).
    per_epoch: usize,
}

/// Mixed-in samples draw their augmentation from another stream than the dataset's samples of
/// the same position.
const MIX_STREAM: u64 = 0x4D49_5853_494D_0001;

/// The pairing and split settings of `cfg` on `ds` with pairing `mode`.
fn run_split(cfg: &TrainConfig, ds: &Dataset, mode: PairingMode) -> RunSplit {
    RunSplit {
        pairing: mode,
        // Fusion needs both members; a sample without a partner cannot be used.
        both_streams: cfg.model.branches == Branches::Fusion,
        val_fraction: cfg.data.val_fraction,
        seed: cfg.train.seed,
        dataset: ds.fingerprint(),
    }
}

/// The frame cache of `ds` when the model reads the camera (built now when missing).
fn frame_cache(
    ds: &Dataset,
    branches: Branches,
    cache_dir: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<Option<FrameCache>> {
    Ok(if branches.uses_camera() {
        Some(FrameCache::open_or_build(ds, cache_dir, progress)?)
    } else {
        None
    })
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
        let settings = run_split(cfg, &ds, mode);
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

        let cache = frame_cache(&ds, branches, cache_dir, progress)?;
        Ok(Prepared {
            ds,
            mode,
            samples,
            train,
            val,
            cache,
            uses_leddar: branches.uses_leddar(),
            preprocess: cfg.preprocess.resolve(),
            augment: Some(cfg.augment).filter(|a| a.enabled && branches.uses_camera()),
            seed: cfg.train.seed,
            run_split: settings,
            warnings,
            mix: None,
        })
    }

    /// Add every frame of the (simulated) dataset at `dir` to the train split, paired as its
    /// streams are (synchronized for the simulator's), with its own frame cache in
    /// `cache_dir`; each epoch trains on `data.sim_mix_per_epoch` of them (see
    /// [`Prepared::epoch_train`]). Val, the run's split record and every evaluation stay the
    /// dataset's own. Returns the number of samples added.
    pub fn mix_in(
        &mut self,
        dir: &Path,
        cfg: &TrainConfig,
        cache_dir: &Path,
        progress: &dyn Fn(usize, usize),
    ) -> Result<usize> {
        if self.mix.is_some() {
            return Err(Error::Data(
                "only one dataset can be mixed into the train split".into(),
            ));
        }
        let ds = Dataset::open(dir)?;
        let branches = cfg.model.branches;
        curb_data::selection::require_streams(&ds, branches)?;
        let pairing = match branches {
            Branches::Camera => PairingMode::CameraOnly,
            Branches::Leddar => PairingMode::LeddarOnly,
            Branches::Fusion => curb_data::pairing::default_mode(&ds),
        };
        let mut added = curb_data::selection::select(&ds, &run_split(cfg, &ds, pairing))?.samples;
        for s in &mut added {
            s.split = Some(Split::Train);
        }
        let cache = frame_cache(&ds, branches, cache_dir, progress)?;
        let start = self.samples.len();
        let n = added.len();
        self.samples.extend(added);
        self.train.extend(start..start + n);
        self.mix = Some(Mix {
            ds,
            cache,
            start,
            per_epoch: cfg.data.sim_mix_per_epoch,
        });
        Ok(n)
    }

    /// The mixed-in samples each epoch trains on, when that is fewer than all of them.
    fn mix_draw(&self) -> Option<usize> {
        let m = self.mix.as_ref()?;
        let mixed = self.samples.len() - m.start;
        (m.per_epoch > 0 && m.per_epoch < mixed).then_some(m.per_epoch)
    }

    /// The train samples of epoch `epoch` (0-based): every train sample of the dataset's own,
    /// then the mixed-in ones, or a draw of `data.sim_mix_per_epoch` of them that is a pure
    /// function of (`seed`, `epoch`), in index order.
    pub fn epoch_train(&self, seed: u64, epoch: usize) -> Vec<usize> {
        let (Some(take), Some(m)) = (self.mix_draw(), self.mix.as_ref()) else {
            return self.train.clone();
        };
        let (own, mut mixed): (Vec<usize>, Vec<usize>) =
            self.train.iter().partition(|&&i| i < m.start);
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed ^ 0x4D49_5845_5045_5245 ^ (epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let (drawn, _) = mixed.partial_shuffle(&mut rng, take);
        drawn.sort_unstable();
        own.into_iter().chain(drawn.iter().copied()).collect()
    }

    /// How many samples [`Prepared::epoch_train`] gives each epoch.
    pub fn epoch_train_len(&self) -> usize {
        match (self.mix_draw(), self.mix.as_ref()) {
            (Some(take), Some(m)) => self.train.iter().filter(|&&i| i < m.start).count() + take,
            _ => self.train.len(),
        }
    }

    /// Mixed-in samples each epoch trains on (`None` without a mix).
    pub fn mixed_per_epoch(&self) -> Option<usize> {
        let m = self.mix.as_ref()?;
        Some(self.mix_draw().unwrap_or(self.samples.len() - m.start))
    }

    /// The number of the dataset's own samples: `samples[..own_samples()]` (the rest are
    /// mixed-in simulated frames, all in train).
    pub fn own_samples(&self) -> usize {
        self.mix.as_ref().map_or(self.samples.len(), |m| m.start)
    }

    /// The root of the mixed-in dataset, if there is one.
    pub fn mixed_root(&self) -> Option<&Path> {
        self.mix.as_ref().map(|m| m.ds.root.as_path())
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
        let own = self.own_samples();
        curb_data::pairing::repair_by_label_with(
            &mut self.samples[..own],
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
        let cache = match &self.mix {
            Some(m) if sample >= m.start => m.cache.as_ref()?,
            _ => self.cache.as_ref()?,
        };
        let mut out = vec![0u8; curb_data::preprocess::IMAGE_PIXELS];
        cache.read_into(c, &mut out).ok()?;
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
        let augment = train_epoch.and(self.augment);
        let own = self.own_samples();
        let loader = Loader::new(
            &self.ds,
            &self.samples[..own],
            self.cache.as_ref(),
            self.preprocess,
            augment,
            inputs,
            self.seed,
        )?;
        let mixed = match &self.mix {
            Some(m) => Some(Loader::new(
                &m.ds,
                &self.samples[m.start..],
                m.cache.as_ref(),
                self.preprocess,
                augment,
                inputs,
                self.seed ^ MIX_STREAM,
            )?),
            None => None,
        };
        Ok(Batches {
            loader,
            mixed,
            own,
            epoch: train_epoch.unwrap_or(0) as u64,
        })
    }
}

/// The batches of one pass (a training epoch or an evaluation); see [`Prepared::batches`].
#[derive(Debug)]
pub struct Batches<'a> {
    /// The dataset's own samples.
    loader: Loader<'a>,
    /// The mixed-in samples (indices from `own` on).
    mixed: Option<Loader<'a>>,
    own: usize,
    epoch: u64,
}

impl Batches<'_> {
    /// Assemble the batch of `idx` (sample indices) into `out`, reusing its buffers: the
    /// dataset's own samples in their order, then the mixed-in ones in theirs.
    pub fn fill(&self, idx: &[usize], out: &mut Batch) -> Result<()> {
        let Some(mixed) = &self.mixed else {
            return Ok(self.loader.batch_into(idx, self.epoch, out)?);
        };
        let (own, other): (Vec<usize>, Vec<usize>) = idx.iter().partition(|&&i| i < self.own);
        self.loader.batch_into(&own, self.epoch, out)?;
        if !other.is_empty() {
            let local: Vec<usize> = other.iter().map(|&i| i - self.own).collect();
            let part = mixed.batch(&local, self.epoch)?;
            out.images.extend_from_slice(&part.images);
            out.leddar.extend_from_slice(&part.leddar);
            out.labels.extend_from_slice(&part.labels);
            out.n += part.n;
        }
        Ok(())
    }
}
