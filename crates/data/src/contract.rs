//! The model I/O contract (data_specs/model-io.md), shared by training, export and every runtime:
//! the graph's tensor names, the [`Branches`] a model uses, the logits → class rule, and the
//! metadata an exported `.onnx` carries in `metadata_props` (repeated in the `model.json`
//! sidecar) so a device runs the exact preprocessing the model was trained with and evaluation
//! picks the run's own frames ([`RunSplit`]). curb-model writes it through
//! [`ModelMeta::to_props`]; curb-infer reads it back through [`ModelMeta::from_props`], which
//! refuses what it does not understand.
use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pairing::PairingMode;
use crate::preprocess::{ImagePreprocess, LeddarPreprocess, Preprocess};
use crate::spec::Label;

/// Version of the model I/O contract the exporter writes (version 2 added
/// [`THRESHOLD_KEY`], version 3 the ground profile's `no_echo_height_m`). Readers also accept
/// versions 1 and 2; version 1's decision threshold is [`DEFAULT_THRESHOLD`].
pub const MODEL_IO_VERSION: u32 = 3;

/// Every `model_io_version` this crate reads.
pub const READABLE_VERSIONS: [u32; 3] = [1, 2, 3];

/// The decision threshold on p(positive) when a model records none: positive when the positive
/// logit is strictly the larger.
pub const DEFAULT_THRESHOLD: f64 = 0.5;

/// Graph input name of the camera tensor, f32 `[N, 1, 225, 225]`.
pub const IMAGE_INPUT: &str = "image";
/// Graph input name of the Leddar tensor, f32 `[N, 16]`.
pub const LEDDAR_INPUT: &str = "leddar";
/// Graph output name of the logits, f32 `[N, 2]` (class order in `class_names`).
pub const LOGITS_OUTPUT: &str = "logits";
/// Name of the symbolic batch axis.
pub const BATCH_DIM: &str = "batch";

/// Metadata keys every export carries, in the order they are written (an export with a
/// [`RunSplit`] adds [`SPLIT_KEY`] after them).
pub const KEYS: [&str; 10] = [
    "curbfuse_version",
    "dataset_spec_version",
    "model_io_version",
    "class_names",
    "image_preprocessing",
    "leddar_preprocessing",
    "preprocess_version",
    "branches",
    "run_id",
    THRESHOLD_KEY,
];

/// Metadata key of the decision threshold on p(positive) (model I/O version 2 on).
pub const THRESHOLD_KEY: &str = "decision_threshold";

/// Optional metadata key: the run's pairing and split settings and dataset identity, as JSON.
pub const SPLIT_KEY: &str = "run_split";

/// The class a model decides from its logits `[negative, positive]` at `threshold` on
/// p(positive): positive when p(positive) > `threshold`, compared exactly as the logit margin
/// `logits[1] − logits[0] > ln(t / (1 − t))` in f64 (so at the default 0.5: positive when its
/// logit is strictly larger; ties are negative, and a model that cannot tell never warns by
/// accident).
pub fn decide(logits: [f32; 2], threshold: f64) -> Label {
    let margin = f64::from(logits[1]) - f64::from(logits[0]);
    if margin > logit(threshold) {
        Label::Positive
    } else {
        Label::Negative
    }
}

/// The log-odds `ln(p / (1 − p))` of a probability (0 at 0.5, ±∞ at 1 and 0).
pub fn logit(p: f64) -> f64 {
    if p == 0.5 { 0.0 } else { (p / (1.0 - p)).ln() }
}

/// Check a decision threshold: finite and strictly inside (0, 1).
pub fn check_threshold(t: f64) -> std::result::Result<(), String> {
    if t.is_finite() && t > 0.0 && t < 1.0 {
        Ok(())
    } else {
        Err(format!("decision threshold must be in (0, 1), got {t}"))
    }
}

/// Numerically stable softmax probability of the positive class from logits
/// `[negative, positive]`.
pub fn p_positive(logits: [f32; 2]) -> f32 {
    let d = logits[1] - logits[0];
    if d >= 0.0 {
        1.0 / (1.0 + (-d).exp())
    } else {
        let e = d.exp();
        e / (1.0 + e)
    }
}

/// How a training run turned its dataset into samples and split them: what evaluation needs to
/// select the same validation frames, plus the identity of the dataset it was made on
/// ([`crate::Dataset::fingerprint`]), so that another dataset is recognized as such.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSplit {
    /// The pairing mode the run's samples were made with.
    pub pairing: PairingMode,
    /// Whether samples lacking a camera or Leddar partner were dropped (fusion pairing).
    pub both_streams: bool,
    /// Share of sessions put in val when the dataset has no `split` column.
    pub val_fraction: f64,
    /// Seed of the pairing draw and of the stratified split.
    pub seed: u64,
    /// Fingerprint of the training dataset's index files; empty when unknown.
    #[serde(default)]
    pub dataset: String,
}

/// Which sensor branches a model uses (and therefore which graph inputs it has). The one
/// definition: curb-model re-exports it for its configs and checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Branches {
    /// Camera and Leddar: inputs `image` and `leddar` (the full FusionNet).
    #[default]
    Fusion,
    /// Camera only: input `image`.
    Camera,
    /// Leddar only: input `leddar`.
    Leddar,
}

impl Branches {
    /// All three, in the order the ablation table lists them.
    pub const ALL: [Branches; 3] = [Branches::Camera, Branches::Leddar, Branches::Fusion];

    /// Whether the model reads the camera image.
    pub fn uses_camera(self) -> bool {
        matches!(self, Branches::Fusion | Branches::Camera)
    }

    /// Whether the model reads the Leddar distances.
    pub fn uses_leddar(self) -> bool {
        matches!(self, Branches::Fusion | Branches::Leddar)
    }

    /// The spelling used in metadata and configs (`fusion`, `camera`, `leddar`).
    pub fn as_str(self) -> &'static str {
        match self {
            Branches::Fusion => "fusion",
            Branches::Camera => "camera",
            Branches::Leddar => "leddar",
        }
    }

    /// Parse [`Branches::as_str`]'s spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "fusion" => Some(Branches::Fusion),
            "camera" => Some(Branches::Camera),
            "leddar" => Some(Branches::Leddar),
            _ => None,
        }
    }

    /// The graph input names in order (`image` before `leddar`).
    pub fn input_names(self) -> &'static [&'static str] {
        match self {
            Branches::Fusion => &[IMAGE_INPUT, LEDDAR_INPUT],
            Branches::Camera => &[IMAGE_INPUT],
            Branches::Leddar => &[LEDDAR_INPUT],
        }
    }
}

impl std::fmt::Display for Branches {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Branches {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Branches::parse(s)
            .ok_or_else(|| format!("unknown branches `{s}` (expected fusion, camera or leddar)"))
    }
}

/// The contract metadata of one exported model (`model.json` has exactly these fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// curbfuse version that exported the model.
    pub curbfuse_version: String,
    /// walker-dataset spec version of the training data.
    pub dataset_spec_version: u32,
    /// Model I/O contract version ([`MODEL_IO_VERSION`]).
    pub model_io_version: u32,
    /// Class names in logit order (`["negative", "positive"]`).
    pub class_names: Vec<String>,
    /// Camera normalization (the fixed steps before it are curb-data's, see `preprocess_version`).
    pub image_preprocessing: ImagePreprocess,
    /// Leddar normalization, metres.
    pub leddar_preprocessing: LeddarPreprocess,
    /// curb-data's `PREPROCESS_VERSION` at export (gray conversion, resize filter, 225×225).
    pub preprocess_version: u32,
    /// Which branches the model uses.
    pub branches: Branches,
    /// Training run id (run directory name), empty when unknown.
    pub run_id: String,
    /// The run's pairing and split settings, when the export knew them (older exports do not
    /// carry them; evaluation then falls back to the dataset's defaults and says so).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_split: Option<RunSplit>,
    /// The decision threshold on p(positive) (the model's operating point; see [`decide`]).
    #[serde(default = "default_threshold")]
    pub decision_threshold: f64,
}

fn default_threshold() -> f64 {
    DEFAULT_THRESHOLD
}

impl ModelMeta {
    /// Metadata for a model trained now with `preprocess` and `branches`.
    pub fn new(
        curbfuse_version: &str,
        preprocess: Preprocess,
        branches: Branches,
        run_id: &str,
    ) -> Self {
        ModelMeta {
            curbfuse_version: curbfuse_version.to_string(),
            dataset_spec_version: crate::spec::SPEC_VERSION,
            model_io_version: MODEL_IO_VERSION,
            class_names: Label::CLASS_NAMES.iter().map(|s| s.to_string()).collect(),
            image_preprocessing: preprocess.image,
            leddar_preprocessing: preprocess.leddar,
            preprocess_version: crate::preprocess::PREPROCESS_VERSION,
            branches,
            run_id: run_id.to_string(),
            run_split: None,
            decision_threshold: DEFAULT_THRESHOLD,
        }
    }

    /// The same metadata with another decision threshold (checked by the reader, not here).
    pub fn with_threshold(mut self, threshold: f64) -> Self {
        self.decision_threshold = threshold;
        self
    }

    /// The same metadata with the run's split settings.
    pub fn with_run_split(mut self, split: Option<RunSplit>) -> Self {
        self.run_split = split;
        self
    }

    /// Both preprocessing parameter sets.
    pub fn preprocess(&self) -> Preprocess {
        Preprocess {
            image: self.image_preprocessing,
            leddar: self.leddar_preprocessing,
        }
    }

    /// The `metadata_props` entries (key, value): numbers as decimal text, structured values
    /// as compact JSON.
    pub fn to_props(&self) -> Vec<(String, String)> {
        let json = |v: serde_json::Result<String>| v.unwrap_or_default();
        let values = [
            self.curbfuse_version.clone(),
            self.dataset_spec_version.to_string(),
            self.model_io_version.to_string(),
            json(serde_json::to_string(&self.class_names)),
            json(serde_json::to_string(&self.image_preprocessing)),
            json(serde_json::to_string(&self.leddar_preprocessing)),
            self.preprocess_version.to_string(),
            self.branches.as_str().to_string(),
            self.run_id.clone(),
            self.decision_threshold.to_string(),
        ];
        let mut props: Vec<(String, String)> =
            KEYS.iter().map(|k| k.to_string()).zip(values).collect();
        if let Some(split) = &self.run_split {
            props.push((SPLIT_KEY.to_string(), json(serde_json::to_string(split))));
        }
        props
    }

    /// Read and check the metadata from `metadata_props` entries of the model at `path`.
    /// Refuses missing keys, unparsable values, an unknown `model_io_version` or
    /// `preprocess_version`, and class names other than `["negative", "positive"]`.
    pub fn from_props(props: &BTreeMap<String, String>, path: &Path) -> Result<Self> {
        let err = |key: &str, message: String| Error::Metadata {
            path: path.to_path_buf(),
            key: key.to_string(),
            message,
        };
        let get = |key: &str| -> Result<&str> {
            props.get(key).map(String::as_str).ok_or_else(|| {
                err(
                    key,
                    "missing (not a curbfuse export, or exported by a version that wrote no \
                     contract metadata)"
                        .into(),
                )
            })
        };
        let int = |key: &str| -> Result<u32> {
            let v = get(key)?;
            v.trim()
                .parse()
                .map_err(|_| err(key, format!("expected an integer, got `{v}`")))
        };
        fn json<T: serde::de::DeserializeOwned>(
            v: &str,
            key: &str,
            err: &dyn Fn(&str, String) -> Error,
        ) -> Result<T> {
            serde_json::from_str(v).map_err(|e| err(key, format!("bad JSON `{v}`: {e}")))
        }

        let model_io_version = int("model_io_version")?;
        if !READABLE_VERSIONS.contains(&model_io_version) {
            return Err(err(
                "model_io_version",
                format!(
                    "version {model_io_version} is not understood by this curbfuse (it reads \
                     versions {READABLE_VERSIONS:?}); use a matching curbfuse or re-export the \
                     model"
                ),
            ));
        }
        // Version 1 has no threshold key: its rule is the default threshold.
        let decision_threshold = if model_io_version >= 2 {
            let v = get(THRESHOLD_KEY)?;
            let t: f64 = v
                .trim()
                .parse()
                .map_err(|_| err(THRESHOLD_KEY, format!("expected a number, got `{v}`")))?;
            check_threshold(t).map_err(|m| err(THRESHOLD_KEY, m))?;
            t
        } else {
            DEFAULT_THRESHOLD
        };
        let preprocess_version = int("preprocess_version")?;
        if preprocess_version != crate::preprocess::PREPROCESS_VERSION {
            return Err(err(
                "preprocess_version",
                format!(
                    "preprocessing version {preprocess_version} differs from this curbfuse's \
                     ({}); the model would see different inputs than in training",
                    crate::preprocess::PREPROCESS_VERSION
                ),
            ));
        }
        let class_names: Vec<String> = json(get("class_names")?, "class_names", &err)?;
        if class_names != Label::CLASS_NAMES {
            return Err(err(
                "class_names",
                format!("expected [\"negative\", \"positive\"], got {class_names:?}"),
            ));
        }
        let image_preprocessing: ImagePreprocess =
            json(get("image_preprocessing")?, "image_preprocessing", &err)?;
        image_preprocessing
            .check()
            .map_err(|m| err("image_preprocessing", m))?;
        let leddar_preprocessing: LeddarPreprocess =
            json(get("leddar_preprocessing")?, "leddar_preprocessing", &err)?;
        leddar_preprocessing
            .check()
            .map_err(|m| err("leddar_preprocessing", m))?;
        let b = get("branches")?;
        let branches = Branches::parse(b).ok_or_else(|| {
            err(
                "branches",
                format!("expected fusion, camera or leddar, got `{b}`"),
            )
        })?;
        Ok(ModelMeta {
            curbfuse_version: get("curbfuse_version")?.to_string(),
            dataset_spec_version: int("dataset_spec_version")?,
            model_io_version,
            class_names,
            image_preprocessing,
            leddar_preprocessing,
            preprocess_version,
            branches,
            run_id: props.get("run_id").cloned().unwrap_or_default(),
            run_split: props
                .get(SPLIT_KEY)
                .map(|v| json(v, SPLIT_KEY, &err))
                .transpose()?,
            decision_threshold,
        })
    }

    /// The `model.json` sidecar text (pretty JSON of this struct).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn props(m: &ModelMeta) -> BTreeMap<String, String> {
        m.to_props().into_iter().collect()
    }

    #[test]
    fn props_round_trip() {
        let m = ModelMeta::new("0.1.0", Preprocess::default(), Branches::Camera, "exp3");
        let back = ModelMeta::from_props(&props(&m), Path::new("m.onnx")).unwrap();
        assert_eq!(back, m);
        assert!(!props(&m).contains_key(SPLIT_KEY));
        let json: ModelMeta = serde_json::from_str(&m.to_json()).unwrap();
        assert_eq!(json, m);
        assert!(!m.to_json().contains(SPLIT_KEY));

        let split = RunSplit {
            pairing: PairingMode::Synchronized { tolerance_ms: 80 },
            both_streams: true,
            val_fraction: 0.2,
            seed: 7,
            dataset: "abc".into(),
        };
        let m = m.with_run_split(Some(split.clone()));
        let back = ModelMeta::from_props(&props(&m), Path::new("m.onnx")).unwrap();
        assert_eq!(back.run_split, Some(split));
        let json: ModelMeta = serde_json::from_str(&m.to_json()).unwrap();
        assert_eq!(json, m);

        let mut p = props(&m);
        p.insert(SPLIT_KEY.into(), "{\"pairing\": 3}".into());
        let e = ModelMeta::from_props(&p, Path::new("m.onnx")).unwrap_err();
        assert!(e.to_string().contains(SPLIT_KEY), "{e}");
    }

    #[test]
    fn decision_rule_and_probability() {
        let t = DEFAULT_THRESHOLD;
        assert_eq!(decide([0.0, 0.1], t), Label::Positive);
        assert_eq!(decide([0.1, 0.0], t), Label::Negative);
        assert_eq!(decide([0.5, 0.5], t), Label::Negative);
        // The smallest positive margin is positive at 0.5, although its f32 probability rounds
        // to exactly 0.5.
        assert_eq!(p_positive([0.0, 1e-8]), 0.5);
        assert_eq!(decide([0.0, 1e-8], t), Label::Positive);
        // Other thresholds compare the margin with the threshold's log-odds.
        assert_eq!(decide([0.0, 1.0], 0.75), Label::Negative); // p = 0.731
        assert_eq!(decide([0.0, 1.2], 0.75), Label::Positive); // p = 0.769
        assert_eq!(decide([0.0, -1.0], 0.2), Label::Positive); // p = 0.269
        assert!(check_threshold(0.0).is_err() && check_threshold(1.0).is_err());
        assert!(check_threshold(f64::NAN).is_err() && check_threshold(0.3).is_ok());
        assert!((p_positive([0.0, 0.0]) - 0.5).abs() < 1e-7);
        assert!(p_positive([-1000.0, 1000.0]) > 0.999);
        assert!(p_positive([1000.0, -1000.0]).is_finite());
    }

    #[test]
    fn refuses_missing_and_unknown_versions() {
        let m = ModelMeta::new("0.1.0", Preprocess::default(), Branches::Fusion, "");
        let mut p = props(&m);
        p.remove("branches");
        let e = ModelMeta::from_props(&p, Path::new("m.onnx"))
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref()
                .is_some_and(|e| e.contains("`branches`") && e.contains("missing")),
            "{e:?}"
        );

        let mut p = props(&m);
        p.insert("model_io_version".into(), "7".into());
        let e = ModelMeta::from_props(&p, Path::new("m.onnx"))
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains("version 7")),
            "{e:?}"
        );

        // Version 1 models carry no threshold and decide at the default.
        let mut p = props(&m.clone().with_threshold(0.2));
        p.remove(THRESHOLD_KEY);
        assert!(ModelMeta::from_props(&p, Path::new("m.onnx")).is_err());
        p.insert("model_io_version".into(), "1".into());
        let v1 = ModelMeta::from_props(&p, Path::new("m.onnx")).unwrap();
        assert_eq!(v1.decision_threshold, DEFAULT_THRESHOLD);
        let mut p = props(&m.clone().with_threshold(0.2));
        assert_eq!(
            ModelMeta::from_props(&p, Path::new("m.onnx"))
                .unwrap()
                .decision_threshold,
            0.2
        );
        p.insert(THRESHOLD_KEY.into(), "1.5".into());
        let e = ModelMeta::from_props(&p, Path::new("m.onnx")).unwrap_err();
        assert!(e.to_string().contains(THRESHOLD_KEY), "{e}");

        let mut p = props(&m);
        p.insert(
            "image_preprocessing".into(),
            "{\"mean\":0.5,\"std\":0}".into(),
        );
        assert!(ModelMeta::from_props(&p, Path::new("m.onnx")).is_err());
    }
}
