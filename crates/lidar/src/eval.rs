//! Evaluation of curb points against ground truth: a detection is correct when it lies within
//! `tolerance_m` (horizontal) of a true curb line; recall is over the visible true curb samples
//! (where a ring passes from road onto the curb or barrier: one per ring crossing), a sample
//! counting as found when a correct detection of the same ring lies within `recall_radius_m` of
//! it. Both are limited to `max_range_m` from the sensor.
use curb_fs::AtPath;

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

/// Which side of a road boundary a reference point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The road's side (`road_side`).
    Road,
    /// The raised side: sidewalk, curb top (`sidewalk_side`).
    Raised,
}

/// One reference point: an index into the scan's points, with its side when the reference says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RefPoint {
    /// Index into the scan's points.
    pub index: usize,
    /// Side of the boundary, from the reference's `kind` column.
    pub side: Option<Side>,
}

/// A reference crossing counts as a curb when its raised side's median height stands at least
/// this above its road side's, metres (the lowest curbs of the paper's urban set; driveways and
/// ramps stay below it).
pub const REFERENCE_STEP_M: f64 = 0.05;

/// The score of one scan against reference points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceScore {
    /// Every ring crossing of the reference.
    pub all: Counts,
    /// The same detections against the crossings with a step of at least [`REFERENCE_STEP_M`]
    /// (both sides known); `None` when the reference gives no sides.
    pub stepped: Option<Counts>,
}

/// Score curb points against reference points of the same scan (such as the road/sidewalk
/// boundary points of a labelled frame): a detection is correct within `tolerance_m`
/// (horizontal) of a reference point; the reference points of one ring form crossings (split
/// where the azimuth jumps by more than 1°), and a crossing is found when a correct detection of
/// that ring lies within `recall_radius_m` of one of its points. Both within `max_range_m`.
/// With sides, recall is also given over the crossings that have a curb's step.
pub fn score_reference(
    curbs: &[CurbPoint],
    points: &[crate::cloud::Point],
    reference: &[RefPoint],
    p: &EvalParams,
) -> ReferenceScore {
    let in_range = |x: f32, y: f32| ((x * x + y * y) as f64).sqrt() <= p.max_range_m;
    let refs: Vec<(&crate::cloud::Point, Option<Side>)> = reference
        .iter()
        .filter_map(|r| points.get(r.index).map(|q| (q, r.side)))
        .filter(|(q, _)| in_range(q.x, q.y))
        .collect();
    let near = |x: f32, y: f32, tol: f64| {
        refs.iter()
            .any(|(q, _)| (((q.x - x).powi(2) + (q.y - y).powi(2)) as f64).sqrt() <= tol)
    };
    let mut all = Counts::default();
    let mut correct = Vec::new();
    for k in curbs.iter().filter(|k| in_range(k.x, k.y)) {
        all.detections += 1;
        if near(k.x, k.y, p.tolerance_m) {
            all.correct += 1;
            correct.push(k);
        }
    }
    let sided = refs.iter().any(|(_, s)| s.is_some());
    let mut stepped = Counts {
        samples: 0,
        found: 0,
        ..all
    };
    type Crossing<'a> = Vec<(f32, &'a crate::cloud::Point, Option<Side>)>;
    let mut by_ring: std::collections::BTreeMap<u16, Crossing> = Default::default();
    for &(q, side) in &refs {
        by_ring
            .entry(q.ring)
            .or_default()
            .push((q.y.atan2(q.x), q, side));
    }
    let gap = 1f32.to_radians();
    for (ring, mut v) in by_ring {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut start = 0;
        for k in 1..=v.len() {
            if k == v.len() || v[k].0 - v[k - 1].0 > gap {
                let crossing = &v[start..k];
                let hit = correct.iter().any(|d| {
                    d.ring == ring
                        && crossing.iter().any(|(_, q, _)| {
                            (((q.x - d.x).powi(2) + (q.y - d.y).powi(2)) as f64).sqrt()
                                <= p.recall_radius_m
                        })
                });
                all.samples += 1;
                all.found += usize::from(hit);
                if step_of(crossing).is_some_and(|h| h >= REFERENCE_STEP_M) {
                    stepped.samples += 1;
                    stepped.found += usize::from(hit);
                }
                start = k;
            }
        }
    }
    ReferenceScore {
        all,
        stepped: sided.then_some(stepped),
    }
}

/// Median height of a crossing's raised side above its road side, metres; `None` without both.
fn step_of(crossing: &[(f32, &crate::cloud::Point, Option<Side>)]) -> Option<f64> {
    let median = |side: Side| {
        let mut z: Vec<f64> = crossing
            .iter()
            .filter(|c| c.2 == Some(side))
            .map(|c| f64::from(c.1.z))
            .collect();
        z.sort_by(f64::total_cmp);
        let n = z.len();
        (n > 0).then(|| (z[(n - 1) / 2] + z[n / 2]) / 2.0)
    };
    Some(median(Side::Raised)? - median(Side::Road)?)
}

/// Read reference points from a CSV whose header has an `index` column (other columns ignored),
/// such as a labelled frame's curb proxy; an optional `kind` column gives each point's side
/// (`road_side`, `sidewalk_side`; any other value: no side).
pub fn read_reference(path: &std::path::Path) -> crate::Result<Vec<RefPoint>> {
    let text = std::fs::read_to_string(path).at(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .map(|(_, h)| h.split(',').map(str::trim).collect())
        .unwrap_or_default();
    let col = |name: &str| header.iter().position(|c| *c == name);
    let index = col("index")
        .ok_or_else(|| crate::Error::format(path, 1, "no `index` column in the header"))?;
    let kind = col("kind");
    lines
        .map(|(i, l)| {
            let cell = |c: usize| l.split(',').nth(c).unwrap_or("").trim();
            let tok = cell(index);
            let index = tok.parse::<usize>().map_err(|_| crate::Error::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                field: "index".into(),
                value: tok.to_string(),
            })?;
            let side = kind.and_then(|c| match cell(c) {
                "road_side" => Some(Side::Road),
                "sidewalk_side" => Some(Side::Raised),
                _ => None,
            });
            Ok(RefPoint { index, side })
        })
        .collect()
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

    #[test]
    fn reference_points_score_precision_and_ring_crossings() {
        use crate::cloud::Point;
        let pt = |x: f32, y: f32, ring: u16| Point {
            x,
            y,
            z: -1.6,
            intensity: 0.0,
            ring,
        };
        // Two crossings on ring 3 (left and right curb), one on ring 4 (left).
        let points = vec![
            pt(10.0, 5.0, 3),
            pt(10.1, 5.0, 3),
            pt(10.0, -5.0, 3),
            pt(12.0, 5.0, 4),
            pt(30.0, 30.0, 5),
        ];
        let cp = |i: usize, x: f32, y: f32, ring: u16| CurbPoint {
            index: i,
            x,
            y,
            z: -1.6,
            ring,
            range_m: (x * x + y * y).sqrt(),
            height_above_road_m: 0.1,
        };
        // A hit on the left crossing of ring 3, one detection off every line.
        let curbs = vec![cp(0, 10.05, 5.1, 3), cp(9, 15.0, 0.0, 3)];
        let plain: Vec<RefPoint> = (0..5).map(|index| RefPoint { index, side: None }).collect();
        let s = score_reference(&curbs, &points, &plain, &EvalParams::default());
        // The ring-5 point lies beyond 40 m.
        let c = s.all;
        assert_eq!((c.detections, c.correct, c.samples, c.found), (2, 1, 3, 1));
        assert_eq!(s.stepped, None);
        // With sides: the found crossing of ring 3 is a driveway (both sides level), ring 4's
        // sidewalk stands 12 cm up, and ring 3's right crossing has one side only.
        let mut points = points;
        points.push(pt(12.0, 5.1, 4));
        points[5].z += 0.12;
        points[1].z += 0.01;
        let side = |index: usize, s: Side| RefPoint {
            index,
            side: Some(s),
        };
        let sided = [
            side(0, Side::Road),
            side(1, Side::Raised),
            side(2, Side::Road),
            side(3, Side::Road),
            side(5, Side::Raised),
        ];
        let s = score_reference(&curbs, &points, &sided, &EvalParams::default());
        assert_eq!(s.all, c);
        let t = s.stepped.unwrap();
        assert_eq!((t.detections, t.correct, t.samples, t.found), (2, 1, 1, 0));
    }
}
