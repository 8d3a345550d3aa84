//! Pairing camera and Leddar frames into samples: `synchronized` (same session, nearest
//! timestamp within a tolerance) or `by-label` (random same-label pairing, reseeded per epoch).
use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::read::Dataset;
use crate::spec::{CameraRecord, Label, LeddarRecord, Split, Tags};
use crate::split::{DEFAULT_VAL_FRACTION, split_items};

/// How camera and Leddar frames become samples. Recorded in every training run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "mode")]
pub enum PairingMode {
    /// Same session, nearest timestamp within `tolerance_ms`.
    Synchronized {
        /// Largest accepted timestamp difference, milliseconds.
        tolerance_ms: i64,
    },
    /// Random same-label pairing (streams recorded separately).
    ByLabel,
    /// Camera frames alone.
    CameraOnly,
    /// Leddar frames alone.
    LeddarOnly,
}

/// One training/evaluation sample: indices into the dataset's streams.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Index into `Dataset::camera`.
    pub camera: Option<usize>,
    /// Index into `Dataset::leddar`.
    pub leddar: Option<usize>,
    /// Label (both members agree).
    pub label: Label,
    /// Session of the sample (the camera's when paired).
    pub session: Option<String>,
    /// Timestamp, milliseconds (the camera's when paired).
    pub timestamp_ms: Option<i64>,
    /// Split from the files, if given; in by-label pairing, the split the pairing drew the
    /// Leddar partner from (camera and Leddar streams are split separately, see [`pair_with`]).
    pub split: Option<Split>,
    /// Condition tags (union of both members').
    pub tags: Tags,
}

/// Default synchronized-pairing tolerance, milliseconds.
pub const DEFAULT_TOLERANCE_MS: i64 = 50;

impl Default for PairingMode {
    fn default() -> Self {
        PairingMode::Synchronized {
            tolerance_ms: DEFAULT_TOLERANCE_MS,
        }
    }
}

impl std::fmt::Display for PairingMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PairingMode::Synchronized { tolerance_ms } => {
                write!(f, "synchronized (tolerance {tolerance_ms} ms)")
            }
            PairingMode::ByLabel => f.write_str("by-label"),
            PairingMode::CameraOnly => f.write_str("camera-only"),
            PairingMode::LeddarOnly => f.write_str("leddar-only"),
        }
    }
}

/// The mode `check` and `train` use when the config names none: camera-only / leddar-only when
/// one stream is absent; synchronized when both streams carry a session and a timestamp on every
/// frame and share at least one session; by-label otherwise.
pub fn default_mode(ds: &Dataset) -> PairingMode {
    let (cam, led) = match (&ds.camera, &ds.leddar) {
        (Some(c), Some(l)) => (c, l),
        (Some(_), None) => return PairingMode::CameraOnly,
        _ => return PairingMode::LeddarOnly,
    };
    let timed_c = cam
        .iter()
        .all(|r| r.session.is_some() && r.timestamp_ms.is_some());
    let timed_l = led
        .iter()
        .all(|r| r.session.is_some() && r.timestamp_ms.is_some());
    if timed_c && timed_l {
        let sessions: std::collections::HashSet<&str> =
            led.iter().filter_map(|r| r.session.as_deref()).collect();
        if cam
            .iter()
            .any(|r| r.session.as_deref().is_some_and(|s| sessions.contains(s)))
        {
            return PairingMode::default();
        }
    }
    PairingMode::ByLabel
}

/// What a pairing produced and dropped.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PairingStats {
    /// Camera frames in the dataset.
    pub camera_frames: usize,
    /// Leddar frames in the dataset.
    pub leddar_frames: usize,
    /// Samples produced.
    pub samples: usize,
    /// Camera frames without a partner (synchronized: none within the tolerance; by-label: no
    /// Leddar frame of that label).
    pub camera_unmatched: usize,
    /// Synchronized: nearest partners whose labels disagree (dropped).
    pub label_mismatch: usize,
    /// Leddar frames used by no sample.
    pub leddar_unused: usize,
}

impl std::fmt::Display for PairingStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} samples from {} camera + {} Leddar frames; dropped: {} camera frames without a \
             partner, {} label mismatches; {} Leddar frames unused",
            self.samples,
            self.camera_frames,
            self.leddar_frames,
            self.camera_unmatched,
            self.label_mismatch,
            self.leddar_unused
        )
    }
}

/// Samples plus what the pairing did.
#[derive(Debug, Clone, PartialEq)]
pub struct Pairing {
    /// The mode used.
    pub mode: PairingMode,
    /// The samples, in camera (or Leddar-only: Leddar) file order.
    pub samples: Vec<Sample>,
    /// Counts.
    pub stats: PairingStats,
    /// Non-fatal findings.
    pub warnings: Vec<String>,
}

/// Options of [`pair_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairOptions {
    /// Seed of the by-label draw and of the per-stream splits it needs.
    pub seed: u64,
    /// By-label: share of each stream's frames (sessions) put in val before drawing partners.
    pub val_fraction: f64,
}

/// Build samples from a dataset ([`pair_with`] with the default val fraction 0.3).
pub fn pair(ds: &Dataset, mode: PairingMode, seed: u64) -> Result<Vec<Sample>> {
    Ok(pair_with(
        ds,
        mode,
        PairOptions {
            seed,
            val_fraction: DEFAULT_VAL_FRACTION,
        },
    )?
    .samples)
}

fn need<'a, T>(
    s: &'a Option<Vec<T>>,
    ds: &Dataset,
    what: &str,
    mode: PairingMode,
) -> Result<&'a [T]> {
    s.as_deref().ok_or_else(|| Error::Dataset {
        path: ds.root.clone(),
        message: format!("pairing {mode} needs {what}, which this dataset does not have"),
    })
}

fn merge_tags(a: &Tags, b: &Tags) -> Tags {
    let mut t = b.clone();
    t.extend(a.iter().map(|(k, v)| (k.clone(), v.clone())));
    t
}

fn camera_sample(c: &CameraRecord, i: usize) -> Sample {
    Sample {
        camera: Some(i),
        leddar: None,
        label: c.label,
        session: c.session.clone(),
        timestamp_ms: c.timestamp_ms,
        split: c.split,
        tags: c.tags.clone(),
    }
}

/// Build samples and report what was paired and dropped.
///
/// - `Synchronized`: each camera frame takes the Leddar frame of the same session with the
///   nearest timestamp (a Leddar frame may serve several camera frames); farther than the
///   tolerance → dropped and counted; labels disagreeing → dropped and counted. Every frame of
///   both streams must carry a session and a timestamp.
/// - `ByLabel`: each stream is split on its own (its `split` column, else stratified by its own
///   sessions, `options.val_fraction`, seeded); each camera frame draws a random Leddar frame of
///   the same label and the same split, so no Leddar frame serves both train and val. When a
///   (label, split) has no Leddar frame, any same-label frame is used and a warning says so.
/// - `CameraOnly` / `LeddarOnly`: one sample per frame of that stream.
pub fn pair_with(ds: &Dataset, mode: PairingMode, options: PairOptions) -> Result<Pairing> {
    let mut stats = PairingStats {
        camera_frames: ds.camera.as_ref().map_or(0, Vec::len),
        leddar_frames: ds.leddar.as_ref().map_or(0, Vec::len),
        ..Default::default()
    };
    let mut warnings = Vec::new();
    let samples = match mode {
        PairingMode::CameraOnly => {
            let cam = need(&ds.camera, ds, "camera.csv", mode)?;
            cam.iter()
                .enumerate()
                .map(|(i, c)| camera_sample(c, i))
                .collect()
        }
        PairingMode::LeddarOnly => {
            let led = need(&ds.leddar, ds, "Leddar frames", mode)?;
            led.iter()
                .enumerate()
                .map(|(i, l)| Sample {
                    camera: None,
                    leddar: Some(i),
                    label: l.label,
                    session: l.session.clone(),
                    timestamp_ms: l.timestamp_ms,
                    split: l.split,
                    tags: l.tags.clone(),
                })
                .collect()
        }
        PairingMode::Synchronized { tolerance_ms } => {
            let cam = need(&ds.camera, ds, "camera.csv", mode)?;
            let led = need(&ds.leddar, ds, "Leddar frames", mode)?;
            synchronized(ds, cam, led, tolerance_ms, &mut stats)?
        }
        PairingMode::ByLabel => {
            let cam = need(&ds.camera, ds, "camera.csv", mode)?;
            let led = need(&ds.leddar, ds, "Leddar frames", mode)?;
            let pools = ByLabelPools::new(cam, led, options);
            let mut samples: Vec<Sample> = cam
                .iter()
                .zip(&pools.camera_splits)
                .enumerate()
                .map(|(i, (c, s))| Sample {
                    split: Some(*s),
                    ..camera_sample(c, i)
                })
                .collect();
            let (unmatched, fallback) = pools.draw(&mut samples, led, options.seed);
            stats.camera_unmatched = unmatched;
            for (label, split, n) in fallback {
                warnings.push(format!(
                    "by-label: no {label} Leddar frame in the {split:?} split; {n} camera frames \
                     paired with {label} Leddar frames of the other split"
                ));
            }
            samples.retain(|s| s.leddar.is_some());
            samples
        }
    };
    stats.samples = samples.len();
    if stats.leddar_frames > 0 && samples.iter().any(|s| s.camera.is_some()) {
        let mut used = vec![false; stats.leddar_frames];
        for s in &samples {
            if let Some(l) = s.leddar {
                used[l] = true;
            }
        }
        stats.leddar_unused = used.iter().filter(|u| !**u).count();
    }
    if samples.is_empty() {
        return Err(Error::Dataset {
            path: ds.root.clone(),
            message: format!("pairing {mode} produced no samples ({stats})"),
        });
    }
    Ok(Pairing {
        mode,
        samples,
        stats,
        warnings,
    })
}

fn synchronized(
    ds: &Dataset,
    cam: &[CameraRecord],
    led: &[LeddarRecord],
    tolerance_ms: i64,
    stats: &mut PairingStats,
) -> Result<Vec<Sample>> {
    let missing = |what: &str, line: usize, file: &str| Error::Invalid {
        path: ds.root.join(file),
        line,
        field: what.to_string(),
        message: "synchronized pairing needs a session and a timestamp_ms on every frame (use \
                  by-label pairing for separately recorded streams)"
            .into(),
    };
    let mut by_session: HashMap<&str, Vec<(i64, usize)>> = HashMap::new();
    for (i, l) in led.iter().enumerate() {
        let (Some(s), Some(t)) = (l.session.as_deref(), l.timestamp_ms) else {
            let field = if l.session.is_none() {
                "session"
            } else {
                "timestamp_ms"
            };
            return Err(missing(field, l.line, crate::read::LEDDAR_CSV));
        };
        by_session.entry(s).or_default().push((t, i));
    }
    for v in by_session.values_mut() {
        v.sort_unstable();
    }
    let mut out = Vec::new();
    for (ci, c) in cam.iter().enumerate() {
        let (Some(s), Some(t)) = (c.session.as_deref(), c.timestamp_ms) else {
            let field = if c.session.is_none() {
                "session"
            } else {
                "timestamp_ms"
            };
            return Err(missing(field, c.line, crate::read::CAMERA_CSV));
        };
        let Some(v) = by_session.get(s) else {
            stats.camera_unmatched += 1;
            continue;
        };
        let k = v.partition_point(|(lt, _)| *lt < t);
        let best = [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter_map(|j| v.get(j))
            .min_by_key(|(lt, _)| (lt - t).abs());
        match best {
            Some(&(lt, li)) if (lt - t).abs() <= tolerance_ms => {
                let l = &led[li];
                if l.label != c.label {
                    stats.label_mismatch += 1;
                    continue;
                }
                out.push(Sample {
                    leddar: Some(li),
                    split: c.split.or(l.split),
                    tags: merge_tags(&c.tags, &l.tags),
                    ..camera_sample(c, ci)
                });
            }
            _ => stats.camera_unmatched += 1,
        }
    }
    Ok(out)
}

/// Seed of the Leddar stream's own split in by-label pairing, so that every epoch's re-draw
/// ([`repair_by_label`]) sees the same Leddar train/val pools whatever the draw seed.
pub const BY_LABEL_LEDDAR_SPLIT_SEED: u64 = 0x1edd_a25e;

/// Leddar frame pools per (label, split) for by-label pairing.
struct ByLabelPools {
    camera_splits: Vec<Split>,
    pools: HashMap<(Label, Split), Vec<usize>>,
    by_label: HashMap<Label, Vec<usize>>,
}

impl ByLabelPools {
    fn new(cam: &[CameraRecord], led: &[LeddarRecord], options: PairOptions) -> Self {
        let ci: Vec<_> = cam
            .iter()
            .map(|r| (r.label, r.session.as_deref(), r.split))
            .collect();
        let li: Vec<_> = led
            .iter()
            .map(|r| (r.label, r.session.as_deref(), r.split))
            .collect();
        let camera_splits = split_items(&ci, options.val_fraction, options.seed).splits;
        let leddar_splits =
            split_items(&li, options.val_fraction, BY_LABEL_LEDDAR_SPLIT_SEED).splits;
        Self::from_leddar_splits(camera_splits, led, &leddar_splits)
    }

    fn from_leddar_splits(camera_splits: Vec<Split>, led: &[LeddarRecord], ls: &[Split]) -> Self {
        let mut pools: HashMap<(Label, Split), Vec<usize>> = HashMap::new();
        let mut by_label: HashMap<Label, Vec<usize>> = HashMap::new();
        for (i, (r, s)) in led.iter().zip(ls).enumerate() {
            pools.entry((r.label, *s)).or_default().push(i);
            by_label.entry(r.label).or_default().push(i);
        }
        ByLabelPools {
            camera_splits,
            pools,
            by_label,
        }
    }

    /// Draw partners; returns (unmatched count, fallbacks as (label, split, count)).
    fn draw(
        &self,
        samples: &mut [Sample],
        _led: &[LeddarRecord],
        seed: u64,
    ) -> (usize, Vec<(Label, Split, usize)>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
        let mut unmatched = 0;
        let mut fallback: HashMap<(Label, Split), usize> = HashMap::new();
        for s in samples.iter_mut() {
            let split = s.split.unwrap_or(Split::Train);
            let pool = match self.pools.get(&(s.label, split)) {
                Some(p) if !p.is_empty() => p,
                _ => match self.by_label.get(&s.label) {
                    Some(p) if !p.is_empty() => {
                        *fallback.entry((s.label, split)).or_default() += 1;
                        p
                    }
                    _ => {
                        unmatched += 1;
                        s.leddar = None;
                        continue;
                    }
                },
            };
            s.leddar = Some(pool[rng.random_range(0..pool.len())]);
        }
        let mut fb: Vec<_> = fallback.into_iter().map(|((l, s), n)| (l, s, n)).collect();
        fb.sort_by_key(|(l, s, _)| (*l, *s == Split::Val));
        (unmatched, fb)
    }
}

/// Re-draw the Leddar partner of every by-label sample (call once per epoch with a new seed,
/// e.g. `seed + epoch`): same label, and a Leddar frame from the same split as the sample. The
/// Leddar stream's split is recomputed exactly as [`pair_with`] made it (its `split` column or
/// [`BY_LABEL_LEDDAR_SPLIT_SEED`]); `val_fraction` must be the one given to `pair_with`
/// ([`DEFAULT_VAL_FRACTION`] for [`pair`]). Samples without a camera frame are left alone.
pub fn repair_by_label_with(
    samples: &mut [Sample],
    ds: &Dataset,
    seed: u64,
    val_fraction: f64,
) -> Result<()> {
    let led = need(&ds.leddar, ds, "Leddar frames", PairingMode::ByLabel)?;
    let li: Vec<_> = led
        .iter()
        .map(|r| (r.label, r.session.as_deref(), r.split))
        .collect();
    let ls = split_items(&li, val_fraction, BY_LABEL_LEDDAR_SPLIT_SEED).splits;
    let pools = ByLabelPools::from_leddar_splits(Vec::new(), led, &ls);
    let mut idx: Vec<usize> = Vec::new();
    let mut sub: Vec<Sample> = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        if s.camera.is_some() {
            idx.push(i);
            sub.push(s.clone());
        }
    }
    pools.draw(&mut sub, led, seed);
    for (i, s) in idx.into_iter().zip(sub) {
        if s.leddar.is_some() {
            samples[i].leddar = s.leddar;
        }
    }
    Ok(())
}

/// [`repair_by_label_with`] with the default val fraction (for samples made by [`pair`]).
pub fn repair_by_label(samples: &mut [Sample], ds: &Dataset, seed: u64) -> Result<()> {
    repair_by_label_with(samples, ds, seed, DEFAULT_VAL_FRACTION)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::path::Path;

    fn example(name: &str) -> Dataset {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data_specs/examples")
            .join(name);
        Dataset::open(&p).unwrap()
    }

    #[test]
    fn synchronized_pairs_nearest_within_tolerance() -> Result<()> {
        let ds = example("walker-small");
        assert_eq!(default_mode(&ds), PairingMode::default());
        let p = pair_with(
            &ds,
            PairingMode::default(),
            PairOptions {
                seed: 0,
                val_fraction: 0.3,
            },
        )?;
        assert_eq!(p.samples.len(), 8);
        for s in &p.samples {
            assert_eq!(s.camera, s.leddar, "example rows are aligned");
        }
        assert_eq!(
            p.samples[0].tags.get("weather").map(String::as_str),
            Some("dry")
        );
        let tight = PairingMode::Synchronized { tolerance_ms: 2 };
        let p = pair_with(
            &ds,
            tight,
            PairOptions {
                seed: 0,
                val_fraction: 0.3,
            },
        )?;
        // |Δt| = 4,3,2,5,2,1,1,1 ms → 5 within 2 ms.
        assert_eq!(p.stats.samples, 5);
        assert_eq!(p.stats.camera_unmatched, 3);
        Ok(())
    }

    #[test]
    fn by_label_keeps_label_and_split_and_reseeds() -> Result<()> {
        let ds = example("walker-ljr");
        assert_eq!(default_mode(&ds), PairingMode::ByLabel);
        let mut s = pair(&ds, PairingMode::ByLabel, 1)?;
        assert_eq!(s.len(), 4);
        let led = ds.leddar.as_ref().unwrap();
        for x in &s {
            assert_eq!(led[x.leddar.unwrap()].label, x.label);
            assert!(x.split.is_some());
        }
        let before = s.clone();
        let mut changed = false;
        for seed in 0..20 {
            repair_by_label(&mut s, &ds, seed)?;
            for (a, b) in s.iter().zip(&before) {
                assert_eq!(led[a.leddar.unwrap()].label, a.label);
                assert_eq!((a.camera, a.split), (b.camera, b.split));
            }
            changed |= s != before;
        }
        assert!(changed, "re-seeding draws other partners");
        assert_eq!(pair(&ds, PairingMode::ByLabel, 1)?, before, "seeded");
        Ok(())
    }

    #[test]
    fn single_stream_modes() -> Result<()> {
        let ds = example("walker-small");
        let c = pair(&ds, PairingMode::CameraOnly, 0)?;
        assert!(c.iter().all(|s| s.leddar.is_none() && s.camera.is_some()));
        let l = pair(&ds, PairingMode::LeddarOnly, 0)?;
        assert_eq!(l.len(), 8);
        assert!(l.iter().all(|s| s.camera.is_none()));
        Ok(())
    }
}
