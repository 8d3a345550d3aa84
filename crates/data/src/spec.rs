//! The walker-dataset v1 types: `dataset.toml`, one camera row, one Leddar row, labels, splits
//! and condition tags. data_specs/walker-dataset-v1.md is the normative text.
use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::preprocess::N_CHANNELS;

/// The dataset spec version this crate reads and writes.
pub const SPEC_VERSION: u32 = 1;

/// `dataset.toml`: the dataset's identity and the Leddar mounting geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetToml {
    /// Must equal [`SPEC_VERSION`].
    pub spec_version: u32,
    /// A short dataset name.
    pub name: String,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Leddar mounting geometry; required when `leddar.csv` or an LJR file is present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leddar: Option<LeddarGeometry>,
    /// Optional LJR recordings (paths relative to the root) used instead of `leddar.csv`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ljr: Vec<LjrSource>,
    /// Optional per-session Leddar mountings (sessions recorded with the unit mounted
    /// otherwise); a session not listed uses `[leddar]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leddar_sessions: Vec<SessionLeddar>,
}

impl DatasetToml {
    /// The Leddar geometry of frames of `session`: its `[[leddar_sessions]]` entry, else
    /// `[leddar]`.
    pub fn leddar_for_session(&self, session: Option<&str>) -> Option<&LeddarGeometry> {
        session
            .and_then(|s| self.leddar_sessions.iter().find(|e| e.session == s))
            .map(|e| &e.leddar)
            .or(self.leddar.as_ref())
    }
}

/// One `[[leddar_sessions]]` entry: the Leddar mounting of one session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionLeddar {
    /// Session name (the `session` column of leddar.csv).
    pub session: String,
    /// Its mounting geometry (same keys as `[leddar]`).
    pub leddar: LeddarGeometry,
}

/// One LJR recording listed in `dataset.toml` with the label and session its frames carry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LjrSource {
    /// Path of the `.ljr` file, relative to the dataset root.
    pub path: PathBuf,
    /// Label of every frame in the file.
    pub label: Label,
    /// Session name; defaults to the file stem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub session: Option<String>,
}

/// Leddar M16 mounting geometry. Angles in degrees below the horizontal, heights in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeddarGeometry {
    /// Height of the sensor's optical centre above the pavement, metres (> 0).
    pub mount_height_m: f64,
    /// Depression angle of channels 1..16 below horizontal, degrees (exactly 16 values, each in
    /// (0, 90]).
    pub channel_depression_deg: Vec<f64>,
    /// Maximum range the sensor reports, metres; farther returns are no-echo. Default 50.
    #[serde(default = "default_max_range")]
    pub max_range_m: f64,
}

fn default_max_range() -> f64 {
    50.0
}

impl Default for LeddarGeometry {
    /// The walker's reference mounting: 0.9 m high, channels fanned 14°–44° below horizontal,
    /// 2° apart, so that on flat pavement the beams land 0.93–3.6 m ahead (the 1–3 m zone).
    fn default() -> Self {
        LeddarGeometry {
            mount_height_m: 0.9,
            channel_depression_deg: (0..N_CHANNELS).map(|i| 14.0 + 2.0 * i as f64).collect(),
            max_range_m: default_max_range(),
        }
    }
}

/// Whole-frame label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Label {
    /// Walking along the pavement (class index 0).
    Negative,
    /// Approaching the curb (class index 1).
    Positive,
}

impl Label {
    /// Class names in model output order (index 0, index 1).
    pub const CLASS_NAMES: [&'static str; 2] = ["negative", "positive"];

    /// Model output index: negative = 0, positive = 1.
    pub fn index(self) -> usize {
        match self {
            Label::Negative => 0,
            Label::Positive => 1,
        }
    }

    /// Inverse of [`Label::index`]; any non-zero index is positive.
    pub fn from_index(i: usize) -> Self {
        if i == 0 {
            Label::Negative
        } else {
            Label::Positive
        }
    }

    /// The spelling used in CSV files.
    pub fn as_str(self) -> &'static str {
        Self::CLASS_NAMES[self.index()]
    }

    /// Parse the CSV spelling (`positive` / `negative`, exact).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "positive" => Some(Label::Positive),
            "negative" => Some(Label::Negative),
            _ => None,
        }
    }
}

impl std::fmt::Display for Label {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Train/validation membership.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training frame.
    Train,
    /// Validation frame.
    Val,
}

impl Split {
    /// Parse the CSV spelling (`train` / `val`).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "train" => Some(Split::Train),
            "val" => Some(Split::Val),
            _ => None,
        }
    }
}

/// Condition tags from the extra CSV columns: column name → cell text (empty cells omitted).
pub type Tags = BTreeMap<String, String>;

/// Distances of the 16 channels in metres, channel 1 first; `None` = no echo.
pub type LeddarDistances = [Option<f32>; N_CHANNELS];

/// One row of `camera.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraRecord {
    /// 1-based line in camera.csv (header = line 1).
    pub line: usize,
    /// Image path relative to the dataset root (validated: exists, inside the root).
    pub path: PathBuf,
    /// Frame label.
    pub label: Label,
    /// Session (one walk); `None` when the column is absent.
    pub session: Option<String>,
    /// Capture time, milliseconds; `None` when the column is absent.
    pub timestamp_ms: Option<i64>,
    /// Split from the `split` column, if any.
    pub split: Option<Split>,
    /// Condition tags.
    pub tags: Tags,
}

/// One Leddar frame (a `leddar.csv` row or an LJR `frame` line).
#[derive(Debug, Clone, PartialEq)]
pub struct LeddarRecord {
    /// 1-based line in its source file.
    pub line: usize,
    /// Frame label.
    pub label: Label,
    /// Session (one walk); `None` when the column is absent.
    pub session: Option<String>,
    /// Capture time, milliseconds.
    pub timestamp_ms: Option<i64>,
    /// Split from the `split` column, if any.
    pub split: Option<Split>,
    /// Channel distances, metres; `None` = no echo.
    pub distances: LeddarDistances,
    /// Channel amplitudes (sensor units) when the file carries them.
    pub amplitudes: Option<[f32; N_CHANNELS]>,
    /// Condition tags.
    pub tags: Tags,
}
