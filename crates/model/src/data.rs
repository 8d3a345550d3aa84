//! From a walker-dataset directory to model batches, through curb-data only: open, pair, split,
//! preprocess (curb-data's one implementation), and assemble `[N,1,225,225]` / `[N,16]` buffers.
use std::path::Path;

use curb_data::preprocess::IMAGE_PIXELS;
use curb_data::{Dataset, Label, PairingMode, Sample, Split};
use rayon::prelude::*;

use crate::config::{PairingChoice, TrainConfig};
use crate::error::{Error, Result};
use crate::model::{Branches, N_CHANNELS};

/// One batch in the model's layout.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// `n·1·225·225` normalized gray values (empty without camera).
    pub images: Vec<f32>,
    /// `n·16` preprocessed Leddar values (empty without Leddar).
    pub leddar: Vec<f32>,
    /// Class index per frame (negative 0, positive 1).
    pub labels: Vec<usize>,
    /// Frames in the batch.
    pub n: usize,
}

/// A dataset ready for training and evaluation: samples with their split, frames decoded once.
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
    /// Gray 225×225 frames per camera record (empty when the camera is unused).
    frames: Vec<Vec<u8>>,
    /// Preprocessed Leddar per Leddar record (empty when the Leddar is unused).
    leddar: Vec<[f32; N_CHANNELS]>,
    /// Preprocessing parameters.
    preprocess: curb_data::Preprocess,
    /// By-label pairing re-draws the Leddar partners each epoch.
    val_fraction: f64,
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
    /// Open `dir`, pair, split and decode every frame the model needs.
    pub fn open(dir: &Path, cfg: &TrainConfig) -> Result<Self> {
        let ds = Dataset::open(dir)?;
        Self::from_dataset(ds, cfg)
    }

    /// [`Prepared::open`] on an opened dataset.
    pub fn from_dataset(ds: Dataset, cfg: &TrainConfig) -> Result<Self> {
        let branches = cfg.model.branches;
        if branches.uses_camera() && ds.camera.is_none() {
            return Err(Error::Data(format!(
                "{}: model.branches = {branches} needs camera.csv, which the dataset lacks",
                ds.root.display()
            )));
        }
        if branches.uses_leddar() && ds.leddar.is_none() {
            return Err(Error::Data(format!(
                "{}: model.branches = {branches} needs Leddar frames, which the dataset lacks",
                ds.root.display()
            )));
        }
        let mode = pairing_mode(cfg, &ds);
        let pairing = curb_data::pairing::pair_with(
            &ds,
            mode,
            curb_data::pairing::PairOptions {
                seed: cfg.train.seed,
                val_fraction: cfg.data.val_fraction,
            },
        )?;
        let mut warnings = ds.warnings.clone();
        warnings.extend(pairing.warnings.iter().cloned());
        let mut samples = pairing.samples;
        // Fusion needs both members; a sample without a partner cannot be used.
        if branches == Branches::Fusion {
            let before = samples.len();
            samples.retain(|s| s.camera.is_some() && s.leddar.is_some());
            if samples.len() < before {
                warnings.push(format!(
                    "{} samples without a partner dropped",
                    before - samples.len()
                ));
            }
        }
        if samples.is_empty() {
            return Err(Error::Data(format!(
                "{}: no samples after pairing ({mode})",
                ds.root.display()
            )));
        }
        let report =
            curb_data::split::split_report(&samples, cfg.data.val_fraction, cfg.train.seed);
        warnings.extend(report.warnings.iter().cloned());
        for (s, sp) in samples.iter_mut().zip(&report.splits) {
            s.split = Some(*sp);
        }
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
                    "val has no {label} frame: its precision/recall are 0 and the metrics are not meaningful"
                ));
            }
            if !train.iter().any(|&i| samples[i].label == label) {
                warnings.push(format!("train has no {label} frame"));
            }
        }
        warnings.sort();
        warnings.dedup();

        let frames = if branches.uses_camera() {
            let cam = ds.camera.as_deref().unwrap_or(&[]);
            let mut used = vec![false; cam.len()];
            for s in &samples {
                if let Some(c) = s.camera {
                    used[c] = true;
                }
            }
            cam.par_iter()
                .zip(used.par_iter())
                .map(|(rec, &u)| {
                    if !u {
                        return Ok(Vec::new());
                    }
                    let f = curb_data::preprocess::load_gray_frame(&ds.image_path(rec))?;
                    Ok(f.0)
                })
                .collect::<Result<Vec<_>>>()?
        } else {
            Vec::new()
        };
        let leddar = if branches.uses_leddar() {
            let led = ds.leddar.as_deref().unwrap_or(&[]);
            led.iter()
                .map(|r| cfg.preprocess.leddar.apply(&r.distances))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Prepared {
            ds,
            mode,
            samples,
            train,
            val,
            frames,
            leddar,
            preprocess: cfg.preprocess,
            val_fraction: cfg.data.val_fraction,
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
            self.val_fraction,
        )?;
        Ok(())
    }

    /// Whether camera frames are loaded.
    pub fn has_camera(&self) -> bool {
        !self.frames.is_empty()
    }

    /// Whether Leddar frames are loaded.
    pub fn has_leddar(&self) -> bool {
        !self.leddar.is_empty()
    }

    /// The gray frame of a sample (225·225 bytes), if it has one.
    pub fn gray(&self, sample: usize) -> Option<&[u8]> {
        let c = self.samples[sample].camera?;
        self.frames
            .get(c)
            .map(|f| f.as_slice())
            .filter(|f| !f.is_empty())
    }

    /// The raw Leddar distances of a sample (metres), if it has them.
    pub fn leddar_distances(&self, sample: usize) -> Option<curb_data::LeddarDistances> {
        let l = self.samples[sample].leddar?;
        self.ds
            .leddar
            .as_ref()
            .and_then(|v| v.get(l))
            .map(|r| r.distances)
    }

    /// A human-readable id of a sample (image path, or `session@timestamp`).
    pub fn sample_id(&self, sample: usize) -> String {
        let s = &self.samples[sample];
        if let (Some(c), Some(cam)) = (s.camera, self.ds.camera.as_ref())
            && let Some(r) = cam.get(c)
        {
            return r.path.display().to_string();
        }
        match (&s.session, s.timestamp_ms) {
            (Some(ss), Some(t)) => format!("{ss}@{t}"),
            _ => format!("sample {sample}"),
        }
    }

    /// Assemble a batch of `idx` (sample indices) into `out`.
    pub fn fill(&self, idx: &[usize], out: &mut Batch) {
        let n = idx.len();
        out.n = n;
        out.labels.clear();
        out.labels
            .extend(idx.iter().map(|&i| self.samples[i].label.index()));
        out.images.clear();
        if self.has_camera() {
            out.images.resize(n * IMAGE_PIXELS, 0.0);
            let ip = self.preprocess.image;
            out.images
                .par_chunks_mut(IMAGE_PIXELS)
                .zip(idx.par_iter())
                .for_each(|(dst, &i)| {
                    if let Some(f) = self.gray(i) {
                        ip.normalize_into(f, dst);
                    }
                });
        }
        out.leddar.clear();
        if self.has_leddar() {
            for &i in idx {
                match self.samples[i].leddar.and_then(|l| self.leddar.get(l)) {
                    Some(v) => out.leddar.extend_from_slice(v),
                    None => out.leddar.extend_from_slice(&[0.0; N_CHANNELS]),
                }
            }
        }
    }
}
