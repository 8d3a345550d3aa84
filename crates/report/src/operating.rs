//! The decision threshold as part of the model: the precision–recall curve of a set of
//! predictions, the threshold that reaches a target positive recall (a miss is the failure
//! that hurts), its statistical margin, and the calibration of the probabilities (reliability
//! bins and expected calibration error).
//!
//! Thresholds are probabilities p(positive) in (0, 1); the decision itself compares logit
//! margins ([`curb_data::contract::decide`]), so a threshold picked here decides exactly as it
//! did when it was picked.
use curb_data::Label;
use curb_data::contract::{check_threshold, decide};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::metrics::Prediction;

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_964;

/// Wilson score interval of a proportion `k / n` at `z` (95 %: 1.96); `[0, 1]` when `n = 0`.
pub fn wilson(k: u64, n: u64, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // At k = 0 and k = n the bounds are exactly 0 and 1; say so rather than round near them.
    let lo = if k == 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    [lo, hi]
}

/// The logit margin `logits[1] − logits[0]` of a prediction (f64), from its logits, else from
/// its probability.
fn margin(p: &Prediction) -> f64 {
    match p.logits {
        Some(l) => f64::from(l[1]) - f64::from(l[0]),
        None => curb_data::contract::logit(f64::from(p.p_positive).clamp(1e-12, 1.0 - 1e-12)),
    }
}

fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Re-decide every prediction that carries logits at `threshold` (the predictions of a
/// baseline without logits keep their decision).
pub fn redecide(preds: &mut [Prediction], threshold: f64) {
    for p in preds {
        if let Some(l) = p.logits {
            p.predicted = decide(l, threshold);
        }
    }
}

/// One point of the precision–recall curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PrPoint {
    /// Decision threshold on p(positive).
    pub threshold: f64,
    /// Positive precision at the threshold (`None` when nothing is predicted positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<f64>,
    /// Positive recall at the threshold.
    pub recall: f64,
}

/// The precision–recall curve: one point per distinct margin (from the highest threshold to
/// the lowest), each the operating point just below that margin. Empty without positives.
pub fn pr_curve(preds: &[Prediction]) -> Vec<PrPoint> {
    let positives = preds.iter().filter(|p| p.truth == Label::Positive).count() as u64;
    if positives == 0 {
        return Vec::new();
    }
    let mut m: Vec<(f64, bool)> = preds
        .iter()
        .map(|p| (margin(p), p.truth == Label::Positive))
        .collect();
    m.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut fp) = (0u64, 0u64);
    let mut out = Vec::new();
    let mut i = 0;
    while i < m.len() {
        let v = m[i].0;
        while i < m.len() && m[i].0 == v {
            if m[i].1 {
                tp += 1
            } else {
                fp += 1
            }
            i += 1;
        }
        let below = m.get(i).map_or(v - 1.0, |n| n.0);
        out.push(PrPoint {
            threshold: sigmoid((v + below) / 2.0),
            precision: Some(tp as f64 / (tp + fp) as f64),
            recall: tp as f64 / positives as f64,
        });
    }
    out
}

/// The threshold that reaches a target positive recall, and what it costs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatingPoint {
    /// The positive recall asked for.
    pub target_recall: f64,
    /// The chosen threshold on p(positive).
    pub threshold: f64,
    /// Positive recall at the threshold on the frames it was chosen on (≥ the target).
    pub recall: f64,
    /// 95 % Wilson interval of that recall: the margin within which it should hold on new
    /// frames of the same kind.
    pub recall_ci95: [f64; 2],
    /// Positive precision at the threshold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<f64>,
    /// Positive precision at the default threshold 0.5, for comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision_at_default: Option<f64>,
    /// Positive recall at the default threshold 0.5.
    pub recall_at_default: f64,
    /// Positive frames (the recall's denominator).
    pub positives: u64,
    /// Positive frames missed at the threshold.
    pub misses: u64,
    /// Negative frames predicted positive at the threshold.
    pub false_alarms: u64,
    /// Negative frames.
    pub negatives: u64,
}

impl OperatingPoint {
    /// One line for the terminal.
    pub fn to_text(&self) -> String {
        let f = crate::metrics::fmt_metric;
        format!(
            "operating point for recall ≥ {}: threshold {:.4}, recall {:.4} (95 % CI {:.4}–{:.4}, \
             {} positives, {} missed), precision {} ({} false alarms of {} negatives); at 0.5: \
             recall {:.4}, precision {}",
            self.target_recall,
            self.threshold,
            self.recall,
            self.recall_ci95[0],
            self.recall_ci95[1],
            self.positives,
            self.misses,
            f(self.precision),
            self.false_alarms,
            self.negatives,
            self.recall_at_default,
            f(self.precision_at_default),
        )
    }
}

fn counts(preds: &[Prediction], threshold: f64) -> (u64, u64, u64, u64) {
    let (mut tp, mut fn_, mut fp, mut tn) = (0, 0, 0, 0);
    for p in preds {
        let positive = margin(p) > curb_data::contract::logit(threshold);
        match (p.truth, positive) {
            (Label::Positive, true) => tp += 1,
            (Label::Positive, false) => fn_ += 1,
            (Label::Negative, true) => fp += 1,
            (Label::Negative, false) => tn += 1,
        }
    }
    (tp, fn_, fp, tn)
}

/// The highest threshold at which the positive recall of `preds` reaches `target_recall`
/// (so the best precision that recall allows), placed halfway between the last positive it
/// must keep and the next lower margin of any frame, so that it does not sit on a frame.
/// Refused without positive frames or with a target outside (0, 1].
pub fn choose_threshold(preds: &[Prediction], target_recall: f64) -> Result<OperatingPoint> {
    if !(target_recall > 0.0 && target_recall <= 1.0) {
        return Err(Error::Invalid(format!(
            "target recall must be in (0, 1], got {target_recall}"
        )));
    }
    let mut pos: Vec<f64> = preds
        .iter()
        .filter(|p| p.truth == Label::Positive)
        .map(margin)
        .collect();
    if pos.is_empty() {
        return Err(Error::Invalid(
            "no positive frame to choose a threshold for a target recall on".into(),
        ));
    }
    pos.sort_by(f64::total_cmp);
    let n = pos.len() as u64;
    // Positives that must be detected, and the margin of the weakest of them.
    let keep = ((target_recall * n as f64) - 1e-9).ceil().max(1.0) as u64;
    let weakest = pos[(n - keep) as usize];
    let below = preds
        .iter()
        .map(margin)
        .filter(|&m| m < weakest)
        .max_by(f64::total_cmp)
        .unwrap_or(weakest - 2.0);
    let mut threshold = sigmoid((weakest + below) / 2.0);
    // Keep it a usable probability (margins beyond ±27 saturate f64's sigmoid).
    threshold = threshold.clamp(1e-12, 1.0 - 1e-12);
    check_threshold(threshold).map_err(Error::Invalid)?;
    let (tp, fn_, fp, tn) = counts(preds, threshold);
    let (tp0, fn0, fp0, _) = counts(preds, curb_data::contract::DEFAULT_THRESHOLD);
    let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
    Ok(OperatingPoint {
        target_recall,
        threshold,
        recall: tp as f64 / n as f64,
        recall_ci95: wilson(tp, n, Z95),
        precision: ratio(tp, tp + fp),
        precision_at_default: ratio(tp0, tp0 + fp0),
        recall_at_default: tp0 as f64 / (tp0 + fn0) as f64,
        positives: n,
        misses: fn_,
        false_alarms: fp,
        negatives: fp + tn,
    })
}

/// One reliability bin: frames whose p(positive) lies in `[lo, hi)` (the last bin includes 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityBin {
    /// Lower edge.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Frames in the bin.
    pub n: u64,
    /// Mean p(positive) of the bin's frames (`None` when empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_p: Option<f64>,
    /// Share of the bin's frames that are positive (`None` when empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positive_rate: Option<f64>,
}

/// Calibration of p(positive): reliability bins and the expected calibration error
/// `Σ n_b / N · |positive_rate_b − mean_p_b|`. Values are rounded to 4 decimals, so that runtimes
/// whose logits agree closely (burn and tract: about 1e-7) report the same document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Expected calibration error, in [0, 1].
    pub ece: f64,
    /// Largest bin gap `|positive_rate − mean_p|` over non-empty bins.
    pub max_gap: f64,
    /// Equal-width bins over [0, 1].
    pub bins: Vec<ReliabilityBin>,
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// Calibration of `preds` in `n_bins` equal-width bins (at least 1).
pub fn calibration(preds: &[Prediction], n_bins: usize) -> Calibration {
    let k = n_bins.max(1);
    let mut sum_p = vec![0.0f64; k];
    let mut pos = vec![0u64; k];
    let mut n = vec![0u64; k];
    for p in preds {
        let v = f64::from(p.p_positive).clamp(0.0, 1.0);
        let b = ((v * k as f64) as usize).min(k - 1);
        sum_p[b] += v;
        n[b] += 1;
        pos[b] += u64::from(p.truth == Label::Positive);
    }
    let total: u64 = n.iter().sum();
    let (mut ece, mut max_gap) = (0.0, 0.0f64);
    let bins = (0..k)
        .map(|b| {
            let (mean_p, rate) = if n[b] > 0 {
                let m = sum_p[b] / n[b] as f64;
                let r = pos[b] as f64 / n[b] as f64;
                let gap = (r - m).abs();
                ece += n[b] as f64 / total as f64 * gap;
                max_gap = max_gap.max(gap);
                (Some(round4(m)), Some(round4(r)))
            } else {
                (None, None)
            };
            ReliabilityBin {
                lo: round4(b as f64 / k as f64),
                hi: round4((b + 1) as f64 / k as f64),
                n: n[b],
                mean_p,
                positive_rate: rate,
            }
        })
        .collect();
    Calibration {
        ece: round4(ece),
        max_gap: round4(max_gap),
        bins,
    }
}

impl Calibration {
    /// One line for the terminal.
    pub fn to_text(&self) -> String {
        format!(
            "calibration: expected calibration error {:.4}, largest bin gap {:.4} ({} bins)",
            self.ece,
            self.max_gap,
            self.bins.len()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pred(truth: Label, margin: f32) -> Prediction {
        Prediction::from_logits(truth, [0.0, margin], String::new(), 0.5)
    }

    /// 10 positives with margins 1..=10 and 10 negatives with margins −10..=−1, plus one
    /// negative at 2.5 (a confident false alarm) and one positive at −3 (a hard miss).
    fn set() -> Vec<Prediction> {
        let mut v: Vec<Prediction> = (1..=10).map(|m| pred(Label::Positive, m as f32)).collect();
        v.extend((1..=10).map(|m| pred(Label::Negative, -(m as f32))));
        v.push(pred(Label::Negative, 2.5));
        v.push(pred(Label::Positive, -3.0));
        v
    }

    #[test]
    fn the_threshold_reaches_the_target_recall_with_the_most_precision() {
        let preds = set();
        // 11 positives; recall 10/11 keeps margins ≥ 1: halfway to the next lower margin (−1).
        let op = choose_threshold(&preds, 0.9).unwrap();
        assert_eq!((op.positives, op.misses, op.false_alarms), (11, 1, 1));
        assert!((op.threshold - 0.5).abs() < 1e-12, "{}", op.threshold);
        assert!(op.recall >= 0.9);
        // Recall 1 must keep the positive at −3: halfway to −4, so four more false alarms.
        let op = choose_threshold(&preds, 1.0).unwrap();
        assert_eq!((op.misses, op.false_alarms), (0, 4));
        assert!((op.threshold - sigmoid(-3.5)).abs() < 1e-12);
        assert_eq!(op.recall, 1.0);
        assert!(op.recall_ci95[0] < 1.0 && op.recall_ci95[1] == 1.0);
        assert_eq!(op.recall_at_default, 10.0 / 11.0);
        // A low target raises the threshold above every negative: only positives ≥ 3 stay.
        let op = choose_threshold(&preds, 0.7).unwrap();
        assert_eq!((op.misses, op.false_alarms), (3, 0));
        assert_eq!(op.precision, Some(1.0));
        // The chosen threshold decides as the contract does.
        let mut again = preds.clone();
        redecide(&mut again, op.threshold);
        let tp = again
            .iter()
            .filter(|p| p.truth == Label::Positive && p.predicted == Label::Positive)
            .count();
        assert_eq!(tp, 8);
        assert!(choose_threshold(&preds, 0.0).is_err());
        assert!(choose_threshold(&preds[10..21], 0.9).is_err());
    }

    #[test]
    fn wilson_interval_matches_reference_values() {
        // Reference: statsmodels proportion_confint(95, 100, method="wilson") = (0.8882, 0.9785).
        let [lo, hi] = wilson(95, 100, Z95);
        assert!(
            (lo - 0.888_2).abs() < 1e-4 && (hi - 0.978_5).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0, Z95), [0.0, 1.0]);
        let [lo, hi] = wilson(10, 10, Z95);
        assert!(hi == 1.0 && (lo - 0.722_5).abs() < 1e-4, "{lo}");
    }

    #[test]
    fn pr_curve_runs_from_strict_to_lenient() {
        let c = pr_curve(&set());
        // 21 distinct margins (−3 is both a positive's and a negative's).
        assert_eq!(c.len(), 21);
        assert_eq!(c[0].precision, Some(1.0));
        assert!((c[0].recall - 1.0 / 11.0).abs() < 1e-12);
        let last = c.last().unwrap();
        assert_eq!(last.recall, 1.0);
        assert!((last.precision.unwrap() - 11.0 / 22.0).abs() < 1e-12);
        assert!(c.windows(2).all(|w| w[0].threshold > w[1].threshold));
        assert!(c.windows(2).all(|w| w[0].recall <= w[1].recall));
    }

    #[test]
    fn calibration_of_perfect_and_overconfident_predictions() {
        // 10 frames at p = 0.8 with 8 positives: calibrated, ECE 0.
        let mut v: Vec<Prediction> = (0..10)
            .map(|i| {
                let t = if i < 8 {
                    Label::Positive
                } else {
                    Label::Negative
                };
                pred(t, (0.8f32 / 0.2).ln())
            })
            .collect();
        let c = calibration(&v, 10);
        assert!(c.ece < 1e-4, "{}", c.ece);
        assert_eq!(c.bins[8].n, 10);
        // Overconfident: the same 10 frames at p ≈ 1: ECE ≈ 0.2.
        for p in &mut v {
            p.p_positive = 0.999;
        }
        let c = calibration(&v, 10);
        assert!((c.ece - 0.199).abs() < 1e-4, "{}", c.ece);
        assert_eq!(c.bins[9].n, 10);
        assert_eq!(calibration(&[], 10).ece, 0.0);
    }
}
