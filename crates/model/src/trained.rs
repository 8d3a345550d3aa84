//! A trained model loaded for evaluation or export: architecture, preprocessing and weights from
//! one checkpoint (`runs/train/<name>/weights/best.ckpt`), in validation mode on the CPU.
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;

use crate::checkpoint::{self, Checkpoint, Header};
use crate::error::{Error, Result};
use crate::model::{Branches, FusionNet, FusionNetConfig, IMAGE_SIZE, N_CHANNELS};

/// Frames per forward pass in [`Trained::logits`] (bounds memory).
const EVAL_CHUNK: usize = 64;

/// A trained FusionNet ready for inference (`valid()` mode: BatchNorm uses running stats).
#[derive(Debug)]
pub struct Trained {
    /// The network, in validation mode on [`Trained::device`].
    pub model: FusionNet,
    /// Its architecture.
    pub config: FusionNetConfig,
    /// The preprocessing it was trained with (apply it through curb-data).
    pub preprocess: curb_data::Preprocess,
    /// The checkpoint header (run id, run config, epoch, …).
    pub header: Header,
    /// The checkpoint file it came from.
    pub path: PathBuf,
    /// The device it runs on (burn-flex CPU).
    pub device: Device,
}

impl Trained {
    /// Load `path`: a checkpoint file, `runs/train/x/weights/best` (the `.ckpt` extension is
    /// optional) or a run directory. Wrong files and weights that do not match the recorded
    /// architecture are refused.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_on(path, &crate::default_device())
    }

    /// [`Trained::load`] onto a given device.
    pub fn load_on(path: &Path, device: &Device) -> Result<Self> {
        Self::load_section(path, "model", device)
    }

    /// The weights of one checkpoint section: `model` (what [`Trained::load`] takes: the weights
    /// to evaluate and export) or, in the `last` checkpoint of a run with a weight average,
    /// `train_model` (the optimizer's own weights).
    pub fn load_section(path: &Path, section: &str, device: &Device) -> Result<Self> {
        let file = checkpoint::resolve(path);
        if !file.is_file() {
            return Err(Error::Checkpoint {
                path: path.to_path_buf(),
                message: format!(
                    "no such checkpoint (tried {} and {}.{})",
                    path.display(),
                    path.display(),
                    checkpoint::EXTENSION
                ),
            });
        }
        let ck = Checkpoint::read(&file)?;
        let model = ck.load_section(section, &file, device)?.valid();
        Ok(Trained {
            model,
            config: ck.header.model.clone(),
            preprocess: ck.header.preprocess,
            header: ck.header,
            path: file,
            device: device.clone(),
        })
    }

    /// The model's branches.
    pub fn branches(&self) -> Branches {
        self.config.branches
    }

    /// Logits [negative, positive] of `n` frames. `images`: `n·225·225` normalized gray values
    /// (may be empty for a Leddar-only model); `leddar`: `n·16` preprocessed values (may be
    /// empty for a camera-only model).
    ///
    /// # Panics
    /// When a needed input has the wrong length (see [`Trained::try_logits`]).
    pub fn logits(&self, images: &[f32], leddar: &[f32], n: usize) -> Vec<[f32; 2]> {
        match self.try_logits(images, leddar, n) {
            Ok(v) => v,
            Err(e) => panic!("{e}"),
        }
    }

    /// [`Trained::logits`] returning an error on wrong input lengths.
    pub fn try_logits(&self, images: &[f32], leddar: &[f32], n: usize) -> Result<Vec<[f32; 2]>> {
        let px = IMAGE_SIZE * IMAGE_SIZE;
        let cam = self.config.branches.uses_camera();
        let led = self.config.branches.uses_leddar();
        if cam && images.len() != n * px {
            return Err(Error::Internal(format!(
                "logits: {} image values for {n} frames (expected {})",
                images.len(),
                n * px
            )));
        }
        if led && leddar.len() != n * N_CHANNELS {
            return Err(Error::Internal(format!(
                "logits: {} leddar values for {n} frames (expected {})",
                leddar.len(),
                n * N_CHANNELS
            )));
        }
        let mut out = Vec::with_capacity(n);
        let mut start = 0;
        while start < n {
            let m = EVAL_CHUNK.min(n - start);
            let img = cam.then(|| {
                Tensor::<4>::from_data(
                    TensorData::new(
                        images[start * px..(start + m) * px].to_vec(),
                        [m, 1, IMAGE_SIZE, IMAGE_SIZE],
                    ),
                    &self.device,
                )
            });
            let ld = led.then(|| {
                Tensor::<2>::from_data(
                    TensorData::new(
                        leddar[start * N_CHANNELS..(start + m) * N_CHANNELS].to_vec(),
                        [m, N_CHANNELS],
                    ),
                    &self.device,
                )
            });
            let logits = self.model.forward(img, ld);
            let v: Vec<f32> = logits
                .into_data()
                .try_into_vec()
                .map_err(|e| Error::Internal(format!("logits: {e:?}")))?;
            out.extend(v.chunks_exact(2).map(|c| [c[0], c[1]]));
            start += m;
        }
        Ok(out)
    }
}

impl curb_report::LogitsSource for Trained {
    fn branches(&self) -> Branches {
        Trained::branches(self)
    }
    fn preprocess(&self) -> curb_data::Preprocess {
        self.preprocess
    }
    fn logits(
        &mut self,
        batch: &curb_data::Batch,
    ) -> std::result::Result<Vec<[f32; 2]>, curb_report::eval::SourceError> {
        Ok(self.try_logits(batch.image(), batch.leddar(), batch.len())?)
    }
    fn runtime(&self) -> &'static str {
        "burn"
    }
    fn threshold(&self) -> f64 {
        self.header.decision_threshold
    }
}
