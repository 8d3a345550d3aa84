//! Per-frame predictions → accuracy, per-class precision/recall/F1, confusion matrix, slices.
use std::collections::BTreeMap;

use curb_data::{Label, Tags};
use serde::{Deserialize, Serialize};

/// One evaluated frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Ground-truth label.
    pub truth: Label,
    /// Predicted label (argmax of the logits, or the baseline's decision).
    pub predicted: Label,
    /// Probability of the positive class, in [0, 1].
    pub p_positive: f32,
    /// Raw logits [negative, positive], when the model produced logits.
    pub logits: Option<[f32; 2]>,
    /// Session of the frame.
    pub session: Option<String>,
    /// Timestamp, milliseconds.
    pub timestamp_ms: Option<i64>,
    /// Condition tags.
    pub tags: Tags,
    /// A human-readable frame id (image path or `session@timestamp`).
    pub id: String,
}

impl Prediction {
    /// A prediction from logits [negative, positive] at the decision `threshold` on
    /// p(positive): the contract's rule decides ([`curb_data::contract::decide`]), softmax gives
    /// p_positive.
    pub fn from_logits(truth: Label, logits: [f32; 2], id: String, threshold: f64) -> Self {
        Prediction {
            truth,
            predicted: curb_data::contract::decide(logits, threshold),
            p_positive: curb_data::contract::p_positive(logits),
            logits: Some(logits),
            session: None,
            timestamp_ms: None,
            tags: Tags::new(),
            id,
        }
    }
}

/// Precision, recall, F1 and support of one class. A ratio whose denominator is zero is
/// undefined, not zero: `None`, printed as `–` and left out of the JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassMetrics {
    /// TP / (TP + FP); `None` when nothing was predicted as this class.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<f64>,
    /// TP / (TP + FN); `None` when the class has no frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recall: Option<f64>,
    /// Harmonic mean of precision and recall (0 when both are 0); `None` when either is undefined.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f1: Option<f64>,
    /// Frames whose truth is this class.
    pub support: u64,
}

/// A metric for the terminal: four decimals, or `–` when undefined.
pub fn fmt_metric(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), |x| format!("{x:.4}"))
}

/// Metrics of one tag slice (`tag=value`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SliceReport {
    /// Frames in the slice.
    pub n: u64,
    /// Accuracy in the slice.
    pub accuracy: f64,
    /// Per-class metrics in the slice.
    pub classes: BTreeMap<String, ClassMetrics>,
    /// `[[tn, fp], [fn, tp]]`.
    pub confusion: [[u64; 2]; 2],
}

/// A whole evaluation: `{"n", "accuracy", "classes", "confusion", "slices"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Frames evaluated.
    pub n: u64,
    /// Fraction of frames whose prediction equals the truth.
    pub accuracy: f64,
    /// `positive` and `negative` metrics.
    pub classes: BTreeMap<String, ClassMetrics>,
    /// `[[tn, fp], [fn, tp]]` (rows = truth negative/positive, columns = predicted).
    pub confusion: [[u64; 2]; 2],
    /// One entry per `tag=value` seen in the frames.
    pub slices: BTreeMap<String, SliceReport>,
}

fn confusion(preds: &[&Prediction]) -> [[u64; 2]; 2] {
    let mut c = [[0u64; 2]; 2];
    for p in preds {
        c[p.truth.index()][p.predicted.index()] += 1;
    }
    c
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

fn defined_ratio(a: u64, b: u64) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

fn class_metrics(c: &[[u64; 2]; 2]) -> BTreeMap<String, ClassMetrics> {
    let mut out = BTreeMap::new();
    for k in 0..2 {
        let tp = c[k][k];
        let fp = c[1 - k][k];
        let fn_ = c[k][1 - k];
        let precision = defined_ratio(tp, tp + fp);
        let recall = defined_ratio(tp, tp + fn_);
        let f1 = match (precision, recall) {
            (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
            (Some(_), Some(_)) => Some(0.0),
            _ => None,
        };
        out.insert(
            Label::CLASS_NAMES[k].to_string(),
            ClassMetrics {
                precision,
                recall,
                f1,
                support: tp + fn_,
            },
        );
    }
    out
}

fn accuracy(c: &[[u64; 2]; 2]) -> (u64, f64) {
    let n = c[0][0] + c[0][1] + c[1][0] + c[1][1];
    (n, ratio(c[0][0] + c[1][1], n))
}

/// Evaluate predictions: totals plus one slice per `tag=value`.
pub fn evaluate(preds: &[Prediction]) -> Report {
    let all: Vec<&Prediction> = preds.iter().collect();
    let c = confusion(&all);
    let (n, acc) = accuracy(&c);
    let mut groups: BTreeMap<String, Vec<&Prediction>> = BTreeMap::new();
    for p in preds {
        for (k, v) in &p.tags {
            groups.entry(format!("{k}={v}")).or_default().push(p);
        }
    }
    let slices = groups
        .into_iter()
        .map(|(key, ps)| {
            let c = confusion(&ps);
            let (n, accuracy) = accuracy(&c);
            (
                key,
                SliceReport {
                    n,
                    accuracy,
                    classes: class_metrics(&c),
                    confusion: c,
                },
            )
        })
        .collect();
    Report {
        n,
        accuracy: acc,
        classes: class_metrics(&c),
        confusion: c,
        slices,
    }
}

impl Report {
    /// Metrics of one class (`"positive"` or `"negative"`).
    pub fn class(&self, label: Label) -> ClassMetrics {
        self.classes
            .get(label.as_str())
            .copied()
            .unwrap_or(ClassMetrics {
                precision: None,
                recall: None,
                f1: None,
                support: 0,
            })
    }

    /// A plain-text summary for the terminal: totals, classes, confusion matrix, slices.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "frames {}  accuracy {:.4}", self.n, self.accuracy);
        let _ = writeln!(
            s,
            "{:<10} {:>9} {:>9} {:>9} {:>8}",
            "class", "precision", "recall", "f1", "support"
        );
        for (name, m) in &self.classes {
            let _ = writeln!(
                s,
                "{:<10} {:>9} {:>9} {:>9} {:>8}",
                name,
                fmt_metric(m.precision),
                fmt_metric(m.recall),
                fmt_metric(m.f1),
                m.support
            );
        }
        let c = &self.confusion;
        let _ = writeln!(
            s,
            "confusion (rows truth, cols predicted: negative, positive)"
        );
        let _ = writeln!(s, "  negative {:>7} {:>7}", c[0][0], c[0][1]);
        let _ = writeln!(s, "  positive {:>7} {:>7}", c[1][0], c[1][1]);
        if !self.slices.is_empty() {
            let _ = writeln!(
                s,
                "{:<28} {:>7} {:>9} {:>10} {:>10}",
                "slice", "n", "accuracy", "pos.recall", "neg.recall"
            );
            for (k, r) in &self.slices {
                let pr = r.classes.get("positive").and_then(|m| m.recall);
                let nr = r.classes.get("negative").and_then(|m| m.recall);
                let _ = writeln!(
                    s,
                    "{:<28} {:>7} {:>9.4} {:>10} {:>10}",
                    k,
                    r.n,
                    r.accuracy,
                    fmt_metric(pr),
                    fmt_metric(nr)
                );
            }
        }
        s
    }

    /// The report as pretty JSON (the `--json` format).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(truth: Label, predicted: Label, tag: &str) -> Prediction {
        let mut tags = Tags::new();
        tags.insert("light".into(), tag.into());
        Prediction {
            truth,
            predicted,
            p_positive: if predicted == Label::Positive {
                0.9
            } else {
                0.1
            },
            logits: None,
            session: None,
            timestamp_ms: None,
            tags,
            id: String::new(),
        }
    }

    #[test]
    fn counts_and_metrics_match_hand_computation() {
        use Label::*;
        let preds = vec![
            p(Positive, Positive, "day"),
            p(Positive, Positive, "day"),
            p(Positive, Negative, "night"),
            p(Negative, Negative, "day"),
            p(Negative, Positive, "night"),
            p(Negative, Negative, "night"),
            p(Negative, Negative, "night"),
        ];
        let r = evaluate(&preds);
        assert_eq!(r.n, 7);
        assert_eq!(r.confusion, [[3, 1], [1, 2]]);
        assert!((r.accuracy - 5.0 / 7.0).abs() < 1e-12);
        let pos = r.class(Positive);
        assert!((pos.precision.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((pos.recall.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        let neg = r.class(Negative);
        assert!((neg.precision.unwrap() - 0.75).abs() < 1e-12);
        assert!((neg.recall.unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(r.slices["light=night"].n, 4);
        assert_eq!(r.slices["light=night"].confusion, [[2, 1], [1, 0]]);
        assert_eq!(r.slices["light=day"].accuracy, 1.0);
    }

    #[test]
    fn a_slice_without_a_class_has_no_recall_for_it() {
        use Label::*;
        let preds = vec![
            p(Positive, Positive, "day"),
            p(Negative, Negative, "day"),
            p(Negative, Negative, "side"),
            p(Negative, Positive, "side"),
        ];
        let r = evaluate(&preds);
        let side = &r.slices["light=side"];
        let pos = side.classes["positive"];
        assert_eq!(pos.support, 0);
        assert_eq!(pos.recall, None, "no positive frame: recall undefined");
        assert_eq!(
            pos.precision,
            Some(0.0),
            "one frame predicted positive, wrongly"
        );
        assert_eq!(pos.f1, None);
        assert_eq!(side.classes["negative"].recall, Some(0.5));
        let text = r.to_text();
        let line = text.lines().find(|l| l.starts_with("light=side")).unwrap();
        let cols: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(cols, ["light=side", "2", "0.5000", "–", "0.5000"], "{line}");
        let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        let pos = &v["slices"]["light=side"]["classes"]["positive"];
        assert!(pos.get("recall").is_none(), "{pos}");
        assert!(pos.get("f1").is_none(), "{pos}");
        assert_eq!(pos["precision"], 0.0);
        assert_eq!(pos["support"], 0);
        let back: Report = serde_json::from_str(&r.to_json()).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn json_has_the_documented_keys() {
        let r = evaluate(&[p(Label::Positive, Label::Positive, "day")]);
        let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        for key in ["n", "accuracy", "classes", "confusion", "slices"] {
            assert!(v.get(key).is_some(), "missing {key}");
        }
        assert!(v["classes"]["positive"].get("f1").is_some());
    }
}
