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
    /// A prediction from logits [negative, positive]: argmax decides, softmax gives p_positive.
    pub fn from_logits(truth: Label, logits: [f32; 2], id: String) -> Self {
        let p = softmax2(logits);
        Prediction {
            truth,
            predicted: if logits[1] > logits[0] {
                Label::Positive
            } else {
                Label::Negative
            },
            p_positive: p,
            logits: Some(logits),
            session: None,
            timestamp_ms: None,
            tags: Tags::new(),
            id,
        }
    }
}

/// Numerically stable softmax probability of class 1 from two logits.
pub fn softmax2(logits: [f32; 2]) -> f32 {
    let d = logits[1] - logits[0];
    if d >= 0.0 {
        1.0 / (1.0 + (-d).exp())
    } else {
        let e = d.exp();
        e / (1.0 + e)
    }
}

/// Precision, recall, F1 and support of one class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassMetrics {
    /// TP / (TP + FP); 0 when nothing was predicted as this class.
    pub precision: f64,
    /// TP / (TP + FN); 0 when the class has no frames.
    pub recall: f64,
    /// Harmonic mean of precision and recall; 0 when both are 0.
    pub f1: f64,
    /// Frames whose truth is this class.
    pub support: u64,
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

fn class_metrics(c: &[[u64; 2]; 2]) -> BTreeMap<String, ClassMetrics> {
    let mut out = BTreeMap::new();
    for k in 0..2 {
        let tp = c[k][k];
        let fp = c[1 - k][k];
        let fn_ = c[k][1 - k];
        let precision = ratio(tp, tp + fp);
        let recall = ratio(tp, tp + fn_);
        let f1 = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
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
                precision: 0.0,
                recall: 0.0,
                f1: 0.0,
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
                "{:<10} {:>9.4} {:>9.4} {:>9.4} {:>8}",
                name, m.precision, m.recall, m.f1, m.support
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
                let pr = r.classes.get("positive").map_or(0.0, |m| m.recall);
                let nr = r.classes.get("negative").map_or(0.0, |m| m.recall);
                let _ = writeln!(
                    s,
                    "{:<28} {:>7} {:>9.4} {:>10.4} {:>10.4}",
                    k, r.n, r.accuracy, pr, nr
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
        assert!((pos.precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((pos.recall - 2.0 / 3.0).abs() < 1e-12);
        let neg = r.class(Negative);
        assert!((neg.precision - 0.75).abs() < 1e-12);
        assert!((neg.recall - 0.75).abs() < 1e-12);
        assert_eq!(r.slices["light=night"].n, 4);
        assert_eq!(r.slices["light=night"].confusion, [[2, 1], [1, 0]]);
        assert_eq!(r.slices["light=day"].accuracy, 1.0);
    }

    #[test]
    fn softmax_is_stable_for_large_logits() {
        assert!((softmax2([0.0, 0.0]) - 0.5).abs() < 1e-7);
        assert!(softmax2([-1000.0, 1000.0]) > 0.999);
        assert!(softmax2([1000.0, -1000.0]) < 1e-3);
        assert!(softmax2([1000.0, -1000.0]).is_finite());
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
