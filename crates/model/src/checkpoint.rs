//! Checkpoint files (`weights/last.ckpt`, `weights/best.ckpt`): one file holding a JSON header
//! (architecture, preprocessing, resolved run config, epoch, step, early-stopping state) and burn
//! burnpack sections (`model`: the weights to evaluate and export; in `last` also the optimizer
//! record, the history and, with a weight average, `train_model`: the optimizer's own weights).
//! One file, written to a temp file, fsynced and renamed, so a kill at any moment leaves the
//! previous checkpoint loadable.
//!
//! Layout: `CURBCKPT` (8 bytes) · format version u32 LE · header length u64 LE · header JSON ·
//! then each section's bytes in header order (lengths in the header).
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use curb_fs::AtPath;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{FusionNet, FusionNetConfig};

const MAGIC: &[u8; 8] = b"CURBCKPT";
/// Checkpoint format version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// File extension of checkpoint files.
pub const EXTENSION: &str = "ckpt";

/// Early-stopping and best-metric bookkeeping carried across epochs (and resumes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Progress {
    /// Epochs completed (1-based count; 0 before the first).
    pub epoch: usize,
    /// Optimizer steps taken so far.
    pub step: u64,
    /// Validation loss of the best epoch (`None` before the first validation): the lowest so
    /// far when `train.monitor` is the val loss.
    pub best_val_loss: Option<f64>,
    /// Validation accuracy of the best epoch (absent in checkpoints of older versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_val_acc: Option<f64>,
    /// Epoch of the best validation figure (`train.monitor`).
    pub best_epoch: usize,
    /// Epochs since the monitored validation figure last improved.
    pub epochs_without_improvement: usize,
}

/// The JSON header of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// `curbfuse-checkpoint`.
    pub format: String,
    /// curb-model's version that wrote it.
    pub writer_version: String,
    /// The architecture (burn config, JSON).
    pub model: FusionNetConfig,
    /// Preprocessing the model was trained with.
    pub preprocess: curb_data::Preprocess,
    /// curb-data preprocessing version.
    pub preprocess_version: u32,
    /// The run's resolved config (TOML text), for `--resume` comparison and provenance.
    pub run_config: String,
    /// Run id (run directory name).
    pub run_id: String,
    /// Training progress when written.
    pub progress: Progress,
    /// The run's pairing and split settings and dataset fingerprint (absent in checkpoints of
    /// older versions): what `val` needs to evaluate the run's own val frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_split: Option<curb_data::RunSplit>,
    /// The model's decision threshold on p(positive) (0.5 in checkpoints that record none):
    /// chosen on the run's val split for `train.target_recall`, carried into the export.
    #[serde(default = "default_threshold")]
    pub decision_threshold: f64,
    /// Section names and byte lengths, in file order.
    pub sections: Vec<(String, u64)>,
}

fn default_threshold() -> f64 {
    curb_data::contract::DEFAULT_THRESHOLD
}

/// A checkpoint in memory: header plus raw sections.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// The header.
    pub header: Header,
    /// (name, bytes) in file order: `model`, then optionally `train_model`, `optimizer`, `history`.
    pub sections: Vec<(String, Vec<u8>)>,
}

impl Checkpoint {
    /// A section's bytes by name.
    pub fn section(&self, name: &str) -> Option<&[u8]> {
        self.sections
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
    }

    /// Serialize to bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut header = self.header.clone();
        header.sections = self
            .sections
            .iter()
            .map(|(n, b)| (n.clone(), b.len() as u64))
            .collect();
        let json = serde_json::to_vec(&header)
            .map_err(|e| Error::Internal(format!("checkpoint header: {e}")))?;
        let total: usize = self.sections.iter().map(|(_, b)| b.len()).sum();
        let mut out = Vec::with_capacity(20 + json.len() + total);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        for (_, b) in &self.sections {
            out.extend_from_slice(b);
        }
        Ok(out)
    }

    /// Parse bytes read from `path` (named in errors).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |m: String| Error::Checkpoint {
            path: path.to_path_buf(),
            message: m,
        };
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(bad(
                "not a curbfuse checkpoint (bad magic; expected a weights/*.ckpt file written by `curbfuse train`)"
                    .into(),
            ));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version != FORMAT_VERSION {
            return Err(bad(format!(
                "checkpoint format {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&bytes[12..20]);
        let hlen = u64::from_le_bytes(len8) as usize;
        let hend = 20usize
            .checked_add(hlen)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| bad("truncated header".into()))?;
        let header: Header =
            serde_json::from_slice(&bytes[20..hend]).map_err(|e| bad(format!("header: {e}")))?;
        let mut pos = hend;
        let mut sections = Vec::new();
        for (name, len) in &header.sections {
            let end = pos
                .checked_add(*len as usize)
                .filter(|&e| e <= bytes.len())
                .ok_or_else(|| bad(format!("truncated section `{name}`")))?;
            sections.push((name.clone(), bytes[pos..end].to_vec()));
            pos = end;
        }
        if pos != bytes.len() {
            return Err(bad(format!(
                "{} trailing bytes after the last section",
                bytes.len() - pos
            )));
        }
        Ok(Checkpoint { header, sections })
    }

    /// Read and parse a checkpoint file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).at(path)?;
        Self::from_bytes(&bytes, path)
    }

    /// Write atomically: temp file beside `path`, fsync, rename, fsync the directory.
    pub fn write(&self, path: &Path) -> Result<()> {
        Ok(curb_data::write::write_atomic(path, &self.to_bytes()?)?)
    }

    /// Load the model section into a freshly built network on `device`. A record that does not
    /// match the architecture in the header is refused with the mismatch named.
    pub fn load_model(&self, path: &Path, device: &burn::prelude::Device) -> Result<FusionNet> {
        self.load_section("model", path, device)
    }

    /// Load the weights of section `name` (`model`: the weights to evaluate and export;
    /// `train_model`: in a `last` checkpoint of a run with a weight average, the optimizer's own
    /// weights) into a freshly built network on `device`.
    pub fn load_section(
        &self,
        name: &str,
        path: &Path,
        device: &burn::prelude::Device,
    ) -> Result<FusionNet> {
        self.header.model.check()?;
        let net = self.header.model.init(device);
        let bytes = self.section(name).ok_or_else(|| Error::Checkpoint {
            path: path.to_path_buf(),
            message: format!("no `{name}` section"),
        })?;
        load_record_into(net, bytes, path)
    }
}

/// Serialize a module's parameters (burnpack bytes).
pub fn model_bytes(net: &FusionNet) -> Result<Vec<u8>> {
    let bytes = net
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::Internal(format!("serializing the model: {e}")))?;
    Ok(bytes.to_vec())
}

/// Apply burnpack `bytes` to `net`, refusing missing, unused or wrongly shaped tensors.
pub fn load_record_into(net: FusionNet, bytes: &[u8], path: &Path) -> Result<FusionNet> {
    let bad = |m: String| Error::Checkpoint {
        path: path.to_path_buf(),
        message: m,
    };
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| bad(format!("model section: {e}")))?;
    net.try_load_record(record).map_err(|e| {
        bad(format!(
            "the weights do not match the architecture ({e}); was it written for another model config?"
        ))
    })
}

/// Resolve a user-given model path: a checkpoint file, `…/weights/best` (extension added), or a
/// run directory (→ `weights/best.ckpt`).
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_file() {
        return path.to_path_buf();
    }
    if path.is_dir() {
        let p = path.join("weights").join(format!("best.{EXTENSION}"));
        if p.is_file() {
            return p;
        }
    }
    let with_ext = path.with_extension(EXTENSION);
    if with_ext.is_file() {
        return with_ext;
    }
    path.to_path_buf()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::Branches;
    use burn::prelude::Device;

    fn header(model: FusionNetConfig) -> Header {
        Header {
            format: "curbfuse-checkpoint".into(),
            writer_version: env!("CARGO_PKG_VERSION").into(),
            model,
            preprocess: curb_data::Preprocess::default(),
            preprocess_version: 1,
            run_config: String::new(),
            run_id: "t".into(),
            progress: Progress::default(),
            run_split: None,
            decision_threshold: 0.5,
            sections: vec![],
        }
    }

    /// A FusionNet config small enough to build and checkpoint in a blink (curb-model's tests).
    pub(crate) fn tiny() -> FusionNetConfig {
        FusionNetConfig::new()
            .with_conv_channels(vec![2, 2])
            .with_ann_widths(vec![4])
            .with_head_widths(vec![3])
    }

    #[test]
    fn roundtrip_keeps_weights_exactly() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let device = Device::flex();
        let net = tiny().init(&device);
        let ck = Checkpoint {
            header: header(tiny()),
            sections: vec![("model".into(), model_bytes(&net)?)],
        };
        let path = dir.path().join("w").join("best.ckpt");
        ck.write(&path)?;
        let back = Checkpoint::read(&path)?;
        assert_eq!(back.header.model, tiny());
        let net2 = back.load_model(&path, &device)?;
        assert_eq!(model_bytes(&net)?, model_bytes(&net2)?);
        assert_eq!(resolve(&dir.path().join("w").join("best")), path);
        Ok(())
    }

    #[test]
    fn weights_of_another_architecture_are_refused() -> Result<()> {
        let device = Device::flex();
        let net = tiny().init(&device);
        let bytes = model_bytes(&net)?;
        let other = tiny().with_ann_widths(vec![5]).init(&device);
        let err = load_record_into(other, &bytes, Path::new("x.ckpt"));
        assert!(matches!(err, Err(Error::Checkpoint { .. })), "{err:?}");
        let other = tiny().with_branches(Branches::Camera).init(&device);
        assert!(load_record_into(other, &bytes, Path::new("x.ckpt")).is_err());
        Ok(())
    }

    #[test]
    fn garbage_and_truncation_are_refused() {
        let p = Path::new("g.ckpt");
        assert!(Checkpoint::from_bytes(b"hello world, not a checkpoint", p).is_err());
        let ck = Checkpoint {
            header: header(tiny()),
            sections: vec![("model".into(), vec![1, 2, 3])],
        };
        let bytes = ck.to_bytes().expect("serialize");
        assert!(Checkpoint::from_bytes(&bytes[..bytes.len() - 1], p).is_err());
        assert!(Checkpoint::from_bytes(&bytes, p).is_ok());
    }
}
