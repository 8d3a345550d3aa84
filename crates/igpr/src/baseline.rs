//! The iGPR baseline classifier: L2-regularised logistic regression on the Leddar curb
//! features, fitted by Newton's method (IRLS) on the train split.
//!
//! Why logistic regression rather than a fixed geometric rule: it returns a probability (the
//! report's precision/recall curves and thresholds need a score), it weighs the counts
//! (`n_below`, `n_no_echo`) that still carry signal when no clean step is found, and the fit is
//! convex and deterministic (no seed, same data → same model). Missing features enter as 0 plus
//! a "defined" indicator, so no NaN is ever used.
use curb_data::Label;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::leddar::LeddarFeatures;

/// Number of model inputs: the 9 features, the "step defined" and "profile defined" flags.
const D: usize = 11;

fn design(f: &LeddarFeatures) -> [f64; D] {
    let v = f.as_vector();
    let mut out = [0.0; D];
    for (o, (x, _)) in out.iter_mut().zip(v.iter()) {
        *o = *x;
    }
    out[9] = f64::from(u8::from(f.step_height_m.is_some()));
    out[10] = f64::from(u8::from(f.n_inliers.is_some()));
    out
}

/// A fitted logistic-regression baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineModel {
    /// Per-input mean used for standardisation.
    pub mean: Vec<f64>,
    /// Per-input standard deviation (1 where the input is constant).
    pub std: Vec<f64>,
    /// Weights on the standardised inputs.
    pub weights: Vec<f64>,
    /// Intercept.
    pub bias: f64,
    /// Decision threshold on p(positive).
    pub threshold: f64,
}

impl BaselineModel {
    /// Fit on labelled frames with L2 strength `l2` (≥ 0, on standardised inputs).
    pub fn fit(train: &[(LeddarFeatures, Label)], l2: f64) -> Result<Self> {
        if !(l2.is_finite() && l2 >= 0.0) {
            return Err(Error::invalid("l2", l2, "must be finite and >= 0"));
        }
        let n = train.len();
        let npos = train.iter().filter(|(_, l)| *l == Label::Positive).count();
        if npos == 0 || npos == n {
            return Err(Error::Baseline {
                reason: format!("need both classes in the train split ({npos} positive of {n})"),
            });
        }
        let xs: Vec<[f64; D]> = train.iter().map(|(f, _)| design(f)).collect();
        let ys: Vec<f64> = train
            .iter()
            .map(|(_, l)| f64::from(u8::from(*l == Label::Positive)))
            .collect();
        let mut mean = vec![0.0; D];
        let mut std = vec![0.0; D];
        for x in &xs {
            for j in 0..D {
                mean[j] += x[j] / n as f64;
            }
        }
        for x in &xs {
            for j in 0..D {
                std[j] += (x[j] - mean[j]).powi(2) / n as f64;
            }
        }
        for s in &mut std {
            *s = if *s > 1e-24 { s.sqrt() } else { 1.0 };
        }
        let z: Vec<[f64; D]> = xs
            .iter()
            .map(|x| {
                let mut o = [0.0; D];
                for j in 0..D {
                    o[j] = (x[j] - mean[j]) / std[j];
                }
                o
            })
            .collect();
        // Newton on [w, b]; a small ridge on every weight (not the bias) keeps separable data
        // finite.
        let l2 = l2.max(1e-6);
        let mut w = [0.0; D + 1];
        for _ in 0..50 {
            let mut g = [0.0; D + 1];
            let mut h = Mat::<f64>::zeros(D + 1, D + 1);
            for (zi, &yi) in z.iter().zip(&ys) {
                let mut a = w[D];
                for j in 0..D {
                    a += w[j] * zi[j];
                }
                let p = 1.0 / (1.0 + (-a).exp());
                let r = p - yi;
                let s = (p * (1.0 - p)).max(1e-12);
                for j in 0..=D {
                    let zj = if j == D { 1.0 } else { zi[j] };
                    g[j] += r * zj;
                    for k in 0..=D {
                        let zk = if k == D { 1.0 } else { zi[k] };
                        h[(j, k)] += s * zj * zk;
                    }
                }
            }
            for j in 0..D {
                g[j] += l2 * w[j];
                h[(j, j)] += l2;
            }
            h[(D, D)] += 1e-9;
            let llt = h.llt(Side::Lower).map_err(|_| Error::Baseline {
                reason: "singular Hessian".into(),
            })?;
            let rhs = Mat::<f64>::from_fn(D + 1, 1, |i, _| g[i]);
            let step = llt.solve(&rhs);
            let mut maxstep: f64 = 0.0;
            for j in 0..=D {
                w[j] -= step[(j, 0)];
                maxstep = maxstep.max(step[(j, 0)].abs());
            }
            if maxstep < 1e-10 {
                break;
            }
        }
        if w.iter().any(|v| !v.is_finite()) {
            return Err(Error::Baseline {
                reason: "logistic regression diverged".into(),
            });
        }
        Ok(BaselineModel {
            mean,
            std,
            weights: w[..D].to_vec(),
            bias: w[D],
            threshold: 0.5,
        })
    }

    /// p(positive) of one frame.
    pub fn proba(&self, f: &LeddarFeatures) -> f64 {
        let x = design(f);
        let mut a = self.bias;
        for j in 0..D {
            a += self.weights[j] * (x[j] - self.mean[j]) / self.std[j];
        }
        1.0 / (1.0 + (-a).exp())
    }

    /// Predicted label and p(positive) of one frame.
    pub fn predict(&self, f: &LeddarFeatures) -> (Label, f64) {
        let p = self.proba(f);
        let l = if p >= self.threshold {
            Label::Positive
        } else {
            Label::Negative
        };
        (l, p)
    }
}

/// Fit the baseline on `train` (features + labels) and predict `val`: (label, p(positive)) per
/// frame, in order. L2 strength 1.0 on standardised inputs.
pub fn baseline_predict(
    train: &[(LeddarFeatures, Label)],
    val: &[LeddarFeatures],
) -> Result<Vec<(Label, f64)>> {
    let m = BaselineModel::fit(train, 1.0)?;
    Ok(val.iter().map(|f| m.predict(f)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::leddar::FeatureStatus;

    fn feat(step: Option<f64>, below: u32) -> LeddarFeatures {
        LeddarFeatures {
            step_detected: Some(step.is_some()),
            step_height_m: step,
            step_distance_m: step.map(|_| 1.0),
            n_inliers: Some(16 - below),
            n_below: Some(below),
            n_above: Some(0),
            residual_rms_m: Some(0.004),
            slope: Some(0.0),
            n_no_echo: 0,
            status: FeatureStatus::Ok,
        }
    }

    #[test]
    fn separates_steps_from_flat_frames() -> Result<()> {
        let mut train = Vec::new();
        for i in 0..20 {
            let h = 0.08 + 0.005 * i as f64;
            train.push((feat(Some(h), 5 + (i % 4)), Label::Positive));
            train.push((feat(None, i % 2), Label::Negative));
        }
        let val = [feat(Some(0.1), 6), feat(None, 0)];
        let out = baseline_predict(&train, &val)?;
        assert_eq!(out[0].0, Label::Positive);
        assert_eq!(out[1].0, Label::Negative);
        assert!(out[0].1 > 0.9 && out[1].1 < 0.1);
        Ok(())
    }

    #[test]
    fn one_class_is_an_error() {
        let train = vec![(feat(None, 0), Label::Negative); 4];
        assert!(matches!(
            baseline_predict(&train, &[]),
            Err(Error::Baseline { .. })
        ));
    }
}
