//! Which samples a run is made of: pair the dataset's streams, drop samples lacking a partner
//! when both streams are needed, and split them. Training and every evaluation call this one
//! function with a run's [`RunSplit`], so `val` on a checkpoint or an exported model sees exactly
//! the frames the run validated on.
use crate::contract::{Branches, RunSplit};
use crate::error::{Error, Result};
use crate::pairing::{PairOptions, PairingMode, Sample, default_mode, pair_with};
use crate::read::Dataset;
use crate::spec::Split;
use crate::split::{DEFAULT_VAL_FRACTION, SplitMethod, split_report};

/// The samples of a dataset under one run's settings, each with its split set.
#[derive(Debug, Clone)]
pub struct Selection {
    /// The settings used (with the pairing mode resolved against the dataset).
    pub settings: RunSplit,
    /// Every sample, with `split` set.
    pub samples: Vec<Sample>,
    /// How the split was decided.
    pub method: SplitMethod,
    /// Non-fatal findings of pairing and split (sorted, without duplicates).
    pub warnings: Vec<String>,
}

impl Selection {
    /// Indices of the samples in `split`.
    pub fn indices(&self, split: Split) -> Vec<usize> {
        (0..self.samples.len())
            .filter(|&i| self.samples[i].split == Some(split))
            .collect()
    }
}

/// Refuse a dataset that lacks a stream a model with `branches` reads.
pub fn require_streams(ds: &Dataset, branches: Branches) -> Result<()> {
    let missing = if branches.uses_camera() && ds.camera.is_none() {
        "camera frames (camera.csv)"
    } else if branches.uses_leddar() && ds.leddar.is_none() {
        "Leddar frames (leddar.csv or LJR)"
    } else {
        return Ok(());
    };
    Err(Error::Dataset {
        path: ds.root.clone(),
        message: format!("a {branches} model needs {missing}, which the dataset lacks"),
    })
}

/// The pairing a model with `branches` gets on `ds` when nothing else is known: its one stream
/// for a single-branch model, the dataset's default mode for fusion.
pub fn branch_default_mode(ds: &Dataset, branches: Branches) -> PairingMode {
    match branches {
        Branches::Camera => PairingMode::CameraOnly,
        Branches::Leddar => PairingMode::LeddarOnly,
        Branches::Fusion => default_mode(ds),
    }
}

/// Default settings for a model with `branches` on `ds` (no run known): the branch's pairing,
/// the default val fraction, `seed`.
pub fn default_settings(ds: &Dataset, branches: Branches, seed: u64) -> RunSplit {
    RunSplit {
        pairing: branch_default_mode(ds, branches),
        both_streams: branches == Branches::Fusion,
        val_fraction: DEFAULT_VAL_FRACTION,
        seed,
        dataset: String::new(),
    }
}

/// Pair `ds` with `settings.pairing`, drop samples without a partner when
/// `settings.both_streams`, and split the rest (`split` column, else stratified by session with
/// `settings.val_fraction` and `settings.seed`).
pub fn select(ds: &Dataset, settings: &RunSplit) -> Result<Selection> {
    let mode = settings.pairing;
    let pairing = pair_with(
        ds,
        mode,
        PairOptions {
            seed: settings.seed,
            val_fraction: settings.val_fraction,
        },
    )?;
    let mut warnings = pairing.warnings;
    let mut samples = pairing.samples;
    if settings.both_streams {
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
        return Err(Error::Dataset {
            path: ds.root.clone(),
            message: format!("no samples after pairing ({mode})"),
        });
    }
    let report = split_report(&samples, settings.val_fraction, settings.seed);
    warnings.extend(report.warnings.iter().cloned());
    for (s, sp) in samples.iter_mut().zip(&report.splits) {
        s.split = Some(*sp);
    }
    warnings.sort();
    warnings.dedup();
    Ok(Selection {
        settings: settings.clone(),
        samples,
        method: report.method,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::Dataset;

    /// A Leddar-only dataset of `sessions` walks, each with 3 negative and 3 positive frames.
    fn walks(sessions: usize) -> (tempfile::TempDir, Dataset) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("dataset.toml"),
            "spec_version = 1\nname = \"walks\"\n[leddar]\nmount_height_m = 0.9\n\
             channel_depression_deg = [30, 32, 34, 36, 38, 40, 42, 44, 46, 48, 50, 52, 54, 56, 58, 60]\n",
        )
        .unwrap();
        let mut csv = String::from("label,session,timestamp_ms");
        for c in 1..=16 {
            csv.push_str(&format!(",d{c:02}"));
        }
        csv.push('\n');
        for s in 0..sessions {
            for k in 0..6 {
                let label = if k < 3 { "negative" } else { "positive" };
                csv.push_str(&format!("{label},walk{s},{}", k * 100));
                for _ in 0..16 {
                    csv.push_str(",1.5");
                }
                csv.push('\n');
            }
        }
        std::fs::write(dir.path().join("leddar.csv"), csv).unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        (dir, ds)
    }

    #[test]
    fn the_val_fraction_and_seed_decide_the_split() {
        let (_dir, ds) = walks(10);
        let mut s = default_settings(&ds, Branches::Leddar, 0);
        assert_eq!(s.pairing, PairingMode::LeddarOnly);
        let a = select(&ds, &s).unwrap();
        assert_eq!(a.samples.len(), 60);
        assert_eq!(
            a.indices(Split::Val).len(),
            18,
            "0.3 of 10 walks of 6 frames"
        );
        s.val_fraction = 0.6;
        let b = select(&ds, &s).unwrap();
        assert_eq!(b.indices(Split::Val).len(), 36);
        let again = select(&ds, &s).unwrap();
        assert_eq!(again.indices(Split::Val), b.indices(Split::Val));
        s.seed = 1;
        let c = select(&ds, &s).unwrap();
        assert_ne!(c.indices(Split::Val), b.indices(Split::Val));
    }

    #[test]
    fn a_model_without_its_stream_is_refused() {
        let (_dir, ds) = walks(2);
        let mut s = default_settings(&ds, Branches::Leddar, 0);
        s.pairing = PairingMode::CameraOnly;
        assert!(select(&ds, &s).is_err());
        assert!(require_streams(&ds, Branches::Leddar).is_ok());
        let e = require_streams(&ds, Branches::Fusion).unwrap_err();
        assert!(e.to_string().contains("needs camera frames"), "{e}");
    }
}
