//! Evaluation of curb points against ground truth: a detection is correct when it lies within
//! `tolerance_m` (horizontal) of a true curb line; recall is over the visible true curb samples
//! (where a ring passes from road onto the curb or barrier: one per ring crossing), a sample
//! counting as found when a correct detection of the same ring lies within `recall_radius_m` of
//! it. Both are limited to `max_range_m` from the sensor.
use crate::candidates::CurbPoint;
use crate::sim::{Polyline, Truth};

/// Evaluation parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalParams {
    /// Match distance, metres.
    pub tolerance_m: f64,
    /// Only detections and samples within this horizontal range count, metres.
    pub max_range_m: f64,
    /// A sample is found by a correct same-ring detection within this distance, metres.
    pub recall_radius_m: f64,
}

impl Default for EvalParams {
    fn default() -> Self {
        EvalParams {
            tolerance_m: 0.3,
            max_range_m: 40.0,
            recall_radius_m: 1.0,
        }
    }
}

/// Match counts; add them up over frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Counts {
    /// Detections within range.
    pub detections: usize,
    /// Of those, within tolerance of a true curb line.
    pub correct: usize,
    /// Visible true samples within range.
    pub samples: usize,
    /// Of those, with a detection within tolerance.
    pub found: usize,
}

impl Counts {
    /// Precision (1 when nothing was detected).
    pub fn precision(&self) -> f64 {
        if self.detections == 0 {
            1.0
        } else {
            self.correct as f64 / self.detections as f64
        }
    }

    /// Recall (1 when nothing was there to find).
    pub fn recall(&self) -> f64 {
        if self.samples == 0 {
            1.0
        } else {
            self.found as f64 / self.samples as f64
        }
    }

    /// F-value, the harmonic mean of precision and recall.
    pub fn f(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// Add another frame's counts.
    pub fn add(&mut self, o: &Counts) {
        self.detections += o.detections;
        self.correct += o.correct;
        self.samples += o.samples;
        self.found += o.found;
    }

    /// `{"precision", "recall", "f", counts…}` for reports.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "precision": self.precision(),
            "recall": self.recall(),
            "f": self.f(),
            "detections": self.detections,
            "correct": self.correct,
            "samples": self.samples,
            "found": self.found,
        })
    }
}

/// Horizontal distance from (x, y) to the nearest polyline, metres.
pub fn dist_to_lines(x: f64, y: f64, lines: &[Polyline]) -> f64 {
    let mut best = f64::INFINITY;
    for l in lines {
        for w in l.points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((x - a[0]) * dx + (y - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (px, py) = (a[0] + t * dx - x, a[1] + t * dy - y);
            best = best.min(px * px + py * py);
        }
    }
    best.sqrt()
}

/// Per-detection correctness (within tolerance of a true line), for all `curbs`.
pub fn correct_mask(curbs: &[CurbPoint], truth: &Truth, p: &EvalParams) -> Vec<bool> {
    curbs
        .iter()
        .map(|c| dist_to_lines(c.x as f64, c.y as f64, &truth.polylines) <= p.tolerance_m)
        .collect()
}

/// Score one frame.
pub fn score_frame(curbs: &[CurbPoint], truth: &Truth, p: &EvalParams) -> Counts {
    let in_range = |x: f64, y: f64| (x * x + y * y).sqrt() <= p.max_range_m;
    let det: Vec<&CurbPoint> = curbs
        .iter()
        .filter(|c| in_range(c.x as f64, c.y as f64))
        .collect();
    let ok: Vec<&CurbPoint> = det
        .iter()
        .copied()
        .filter(|c| dist_to_lines(c.x as f64, c.y as f64, &truth.polylines) <= p.tolerance_m)
        .collect();
    let correct = ok.len();
    let r2 = p.recall_radius_m * p.recall_radius_m;
    let mut samples = 0;
    let mut found = 0;
    for v in truth.visible.iter().filter(|v| in_range(v[0], v[1])) {
        samples += 1;
        if ok.iter().any(|c| {
            c.ring as f64 == v[2] && (c.x as f64 - v[0]).powi(2) + (c.y as f64 - v[1]).powi(2) <= r2
        }) {
            found += 1;
        }
    }
    Counts {
        detections: det.len(),
        correct,
        samples,
        found,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SceneKind;

    fn cp(x: f32, y: f32) -> CurbPoint {
        CurbPoint {
            index: 0,
            x,
            y,
            z: 0.0,
            ring: 0,
            range_m: 0.0,
            height_above_road_m: 0.1,
        }
    }

    #[test]
    fn precision_recall_f() {
        let t = Truth {
            synthetic: true,
            scene: SceneKind::Urban,
            layout: "straight".into(),
            curb_height_m: 0.1,
            polylines: vec![Polyline {
                points: vec![[-50.0, 5.0], [50.0, 5.0]],
                height_m: 0.1,
            }],
            visible: vec![[10.0, 5.0, 0.0], [20.0, 5.0, 1.0], [60.0, 5.0, 2.0]],
            seed: 0,
            points: 0,
        };
        let c = score_frame(
            &[cp(10.1, 5.2), cp(15.0, 2.0), cp(20.5, 5.1), cp(70.0, 5.0)],
            &t,
            &EvalParams::default(),
        );
        // (20.5, 5.1) is correct but on ring 0, not the sample's ring 1.
        assert_eq!(
            c,
            Counts {
                detections: 3,
                correct: 2,
                samples: 2,
                found: 1
            }
        );
        assert!((c.f() - 2.0 * (2.0 / 3.0 * 0.5) / (2.0 / 3.0 + 0.5)).abs() < 1e-12);
    }
}
