//! Accuracy of the Leddar features against ground truth (a simulator's, which knows the true step
//! and which returns are spurious): step detection rate, median step height and distance errors,
//! false steps on frames without an edge, and the iGPR outlier recall on spurious returns.
//!
//! A step counts when the true drop is at least [`MIN_STEP_M`] and its edge lies inside the
//! beams' footprint on flat ground (an edge outside it cannot be seen); a frame counts as
//! edge-free when no edge is in the footprint, no beam met the ground beyond an edge (the
//! walker's pitch tilts the fan past the footprint) or a wall or obstacle, and no wall stands
//! within 0.3 m beyond the footprint.
use curb_data::{LeddarDistances, LeddarGeometry, N_CHANNELS};
use curb_gp::robust::median;

use crate::leddar::{FeatureStatus, LeddarAnalysis};

/// The smallest true drop that counts as a step, metres.
pub const MIN_STEP_M: f64 = 0.05;

/// What is known about one channel of a frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ChannelTruth {
    /// The reported echo is a spurious return (not a point of the ground profile).
    pub spurious: bool,
    /// Noise-free range of the beam's geometric hit, metres.
    pub true_range_m: f64,
    /// Depression angle of the beam, degrees.
    pub depression_deg: f64,
    /// The beam hit the pavement the walker is on.
    pub pavement: bool,
    /// The beam met the ground beyond an edge with a drop (the road below a curb, a lower
    /// pavement).
    pub beyond_edge: bool,
    /// The beam met a wall or an obstacle (car, pole, pedestrian) rather than the ground.
    pub obstacle: bool,
}

/// What is known about one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameTruth {
    /// Height of the drop at the edge ahead, metres (0 without one).
    pub step_height_m: f64,
    /// Forward distance from the ground point below the sensor to that edge, metres.
    pub step_distance_m: Option<f64>,
    /// Forward distance to a wall ahead, metres.
    pub wall_distance_m: Option<f64>,
    /// Per channel.
    pub channels: [ChannelTruth; N_CHANNELS],
}

/// The accuracy figures over all scored frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Accuracy {
    /// Frames with a true step (≥ [`MIN_STEP_M`]) whose edge lies inside the footprint.
    pub step_frames: usize,
    /// Of those, frames where a step was detected.
    pub step_detected: usize,
    /// Step frames where at least one real echo (not spurious) came from beyond the edge: a
    /// drop the returns can show at all (the others lost every such echo: dark or wet
    /// asphalt, dropouts).
    pub seen_step_frames: usize,
    /// Of those, frames where a step was detected.
    pub seen_step_detected: usize,
    /// Median |estimated − true| step height over detected step frames, metres.
    pub median_step_height_error_m: Option<f64>,
    /// Median |estimated − true| step distance over detected step frames, metres.
    pub median_step_distance_error_m: Option<f64>,
    /// Edge-free frames on which a step was reported.
    pub false_step_frames: usize,
    /// Edge-free frames.
    pub flat_frames: usize,
    /// Spurious returns among the returns of fitted frames.
    pub spurious_returns: usize,
    /// Of those, the ones iGPR called outliers.
    pub spurious_outliers: usize,
    /// Spurious returns more than 3 cm above the true ground along their beam.
    pub spurious_returns_off_ground: usize,
    /// Of those, the ones iGPR called outliers.
    pub spurious_outliers_off_ground: usize,
    /// Pavement returns (not spurious) of fitted frames.
    pub pavement_returns: usize,
    /// Of those, the ones iGPR wrongly called outliers.
    pub pavement_outliers: usize,
    /// Frames whose features were (partly) undefined.
    pub undefined_frames: usize,
}

/// `a / b`, `None` when `b` is 0.
pub fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

impl Accuracy {
    /// Fraction of step frames with a detected step.
    pub fn detection_rate(&self) -> Option<f64> {
        ratio(self.step_detected, self.step_frames)
    }

    /// Fraction of the seen step frames (an echo from beyond the edge) with a detected step.
    pub fn seen_detection_rate(&self) -> Option<f64> {
        ratio(self.seen_step_detected, self.seen_step_frames)
    }

    /// Fraction of spurious returns called outliers.
    pub fn outlier_recall(&self) -> Option<f64> {
        ratio(self.spurious_outliers, self.spurious_returns)
    }

    /// Outlier recall over the spurious returns more than 3 cm off the ground.
    pub fn outlier_recall_off_ground(&self) -> Option<f64> {
        ratio(
            self.spurious_outliers_off_ground,
            self.spurious_returns_off_ground,
        )
    }

    /// Fraction of pavement returns wrongly called outliers.
    pub fn pavement_false_outlier_rate(&self) -> Option<f64> {
        ratio(self.pavement_outliers, self.pavement_returns)
    }
}

/// Accumulates [`Accuracy`] frame by frame.
#[derive(Debug, Clone)]
pub struct Scorer {
    foot_min_m: f64,
    foot_max_m: f64,
    dh: Vec<f64>,
    dd: Vec<f64>,
    acc: Accuracy,
}

impl Scorer {
    /// A scorer for frames of a sensor with this geometry (its footprint on flat ground decides
    /// which edges are in view).
    pub fn new(geometry: &LeddarGeometry) -> Self {
        let mut s = Scorer {
            foot_min_m: 0.0,
            foot_max_m: 0.0,
            dh: Vec::new(),
            dd: Vec::new(),
            acc: Accuracy::default(),
        };
        s.set_geometry(geometry);
        s
    }

    /// Score the next frames as seen by a sensor with this geometry (datasets whose sessions
    /// were recorded with the sensor mounted otherwise).
    pub fn set_geometry(&mut self, geometry: &LeddarGeometry) {
        let h = geometry.mount_height_m;
        (self.foot_min_m, self.foot_max_m) = geometry
            .channel_depression_deg
            .iter()
            .map(|a| h / a.to_radians().tan())
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    }

    /// The nearest and farthest forward distance the beams reach on flat ground, metres.
    pub fn footprint_m(&self) -> (f64, f64) {
        (self.foot_min_m, self.foot_max_m)
    }

    /// Score one frame: its analysis, the distances it was computed from, and the truth.
    pub fn add(&mut self, a: &LeddarAnalysis, distances: &LeddarDistances, t: &FrameTruth) {
        let (fmin, fmax) = (self.foot_min_m, self.foot_max_m);
        let acc = &mut self.acc;
        if a.features.status != FeatureStatus::Ok {
            acc.undefined_frames += 1;
        }
        let det = a.features.step_detected == Some(true);
        let visible = t
            .step_distance_m
            .is_some_and(|d| d > fmin && d < fmax - 0.05);
        if visible && t.step_height_m >= MIN_STEP_M {
            acc.step_frames += 1;
            let seen = t
                .channels
                .iter()
                .zip(distances)
                .any(|(c, d)| c.beyond_edge && !c.spurious && d.is_some());
            acc.seen_step_frames += usize::from(seen);
            acc.seen_step_detected += usize::from(seen && det);
            if det {
                acc.step_detected += 1;
                if let (Some(eh), Some(ed), Some(td)) = (
                    a.features.step_height_m,
                    a.features.step_distance_m,
                    t.step_distance_m,
                ) {
                    self.dh.push((eh - t.step_height_m).abs());
                    self.dd.push((ed - td).abs());
                }
            }
        } else if !visible
            && !t.channels.iter().any(|c| c.beyond_edge || c.obstacle)
            && t.wall_distance_m.is_none_or(|w| w > fmax + 0.3)
        {
            acc.flat_frames += 1;
            if det {
                acc.false_step_frames += 1;
            }
        }
        let Some(fit) = &a.fit else { return };
        for (k, p) in a.points.iter().enumerate() {
            let c = &t.channels[p.channel];
            let outlier = !fit.inliers[k];
            if c.spurious {
                acc.spurious_returns += 1;
                acc.spurious_outliers += usize::from(outlier);
                // Height of the spurious point above the true ground hit along the same beam.
                let d = distances[p.channel].map_or(0.0, f64::from);
                let off = (c.true_range_m - d) * c.depression_deg.to_radians().sin();
                if off > 0.03 {
                    acc.spurious_returns_off_ground += 1;
                    acc.spurious_outliers_off_ground += usize::from(outlier);
                }
            } else if c.pavement {
                acc.pavement_returns += 1;
                acc.pavement_outliers += usize::from(outlier);
            }
        }
    }

    /// The figures so far (medians over the detected step frames).
    pub fn finish(self) -> Accuracy {
        let med = |v: &[f64]| (!v.is_empty()).then(|| median(v));
        Accuracy {
            median_step_height_error_m: med(&self.dh),
            median_step_distance_error_m: med(&self.dd),
            ..self.acc
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FeatureExtractor, LeddarParams};

    type R = std::result::Result<(), Box<dyn std::error::Error>>;

    /// Distances (pavement up to `edge_m`, then `drop_m` lower) and the matching truth.
    fn frame(g: &LeddarGeometry, edge_m: f64, drop_m: f64) -> (LeddarDistances, FrameTruth) {
        let mut d = [None; N_CHANNELS];
        let mut t = FrameTruth {
            step_height_m: drop_m,
            step_distance_m: Some(edge_m),
            ..FrameTruth::default()
        };
        for (c, a) in g.channel_depression_deg.iter().enumerate() {
            let (s, tn) = (a.to_radians().sin(), a.to_radians().tan());
            let beyond = g.mount_height_m / tn > edge_m;
            let h = g.mount_height_m + if beyond { drop_m } else { 0.0 };
            let r = h / s + 0.003 * (c as f64 * 2.399).sin();
            d[c] = Some(r as f32);
            t.channels[c] = ChannelTruth {
                spurious: false,
                true_range_m: r,
                depression_deg: *a,
                pavement: !beyond,
                beyond_edge: beyond && drop_m > 0.0,
                obstacle: false,
            };
        }
        (d, t)
    }

    fn score(
        frames: &[(LeddarDistances, FrameTruth)],
    ) -> std::result::Result<Accuracy, crate::Error> {
        let g = LeddarGeometry::default();
        let ex = FeatureExtractor::new(&g, LeddarParams::default())?;
        let mut s = Scorer::new(&g);
        for (d, t) in frames {
            s.add(&ex.analyse(d)?, d, t);
        }
        Ok(s.finish())
    }

    #[test]
    fn a_visible_step_is_detected_and_measured() -> R {
        let g = LeddarGeometry::default();
        let (lo, hi) = Scorer::new(&g).footprint_m();
        let edge = 0.5 * (lo + hi);
        let a = score(&[frame(&g, edge, 0.12)])?;
        assert_eq!((a.step_frames, a.step_detected, a.flat_frames), (1, 1, 0));
        assert_eq!(a.detection_rate(), Some(1.0));
        let dh = a.median_step_height_error_m.ok_or("no height error")?;
        let dd = a.median_step_distance_error_m.ok_or("no distance error")?;
        assert!(dh < 0.015 && dd < 0.1, "dh {dh} dd {dd}");
        assert_eq!(a.undefined_frames, 0);
        Ok(())
    }

    #[test]
    fn a_step_without_an_echo_from_beyond_is_counted_but_not_seen() -> R {
        let g = LeddarGeometry::default();
        let (lo, hi) = Scorer::new(&g).footprint_m();
        let seen = frame(&g, 0.5 * (lo + hi), 0.12);
        // The same step with every beam beyond the edge lost (dark wet asphalt), and one
        // whose only echo from beyond is spurious.
        let mut lost = seen;
        let mut spurious_only = seen;
        let mut first = true;
        for c in 0..N_CHANNELS {
            if lost.1.channels[c].beyond_edge {
                lost.0[c] = None;
                if first {
                    spurious_only.1.channels[c].spurious = true;
                    first = false;
                } else {
                    spurious_only.0[c] = None;
                }
            }
        }
        assert!(!first, "the step frame has beams beyond its edge");
        let a = score(&[seen, lost, spurious_only])?;
        assert_eq!((a.step_frames, a.seen_step_frames), (3, 1));
        assert_eq!(a.seen_step_detected, 1);
        assert_eq!(a.seen_detection_rate(), Some(1.0));
        assert!(a.step_detected >= 1);
        Ok(())
    }

    #[test]
    fn edge_free_and_ambiguous_frames_are_told_apart() -> R {
        let g = LeddarGeometry::default();
        let (lo, hi) = Scorer::new(&g).footprint_m();
        // An edge beyond the footprint, no wall: edge-free, and no step is reported there.
        let far = frame(&g, hi + 2.0, 0.12);
        // The same with a wall just beyond the footprint: not scored as edge-free.
        let mut walled = far;
        walled.1.wall_distance_m = Some(hi + 0.1);
        // A 2 cm drop in view: neither a step frame nor edge-free.
        let small = frame(&g, 0.5 * (lo + hi), 0.02);
        // An edge just past the footprint that the farthest beam still meets (walker pitched
        // up): not edge-free either.
        let mut seen = frame(&g, hi + 0.1, 0.12);
        seen.1.channels[0].beyond_edge = true;
        // Flat pavement but a beam on a parked car: not edge-free.
        let mut blocked = frame(&g, hi + 2.0, 0.12);
        blocked.1.channels[0].obstacle = true;
        let a = score(&[far, walled, small, seen, blocked])?;
        assert_eq!(
            (a.step_frames, a.flat_frames, a.false_step_frames),
            (0, 1, 0)
        );
        assert_eq!(a.median_step_height_error_m, None);
        assert_eq!(a.detection_rate(), None);
        Ok(())
    }

    #[test]
    fn spurious_returns_count_towards_outlier_recall() -> R {
        let g = LeddarGeometry::default();
        let (mut d, mut t) = frame(&g, 10.0, 0.0);
        // Channel 6 reports a return 60 % of the way to the ground: 0.35 m or more above it.
        let c = 6;
        d[c] = Some((0.6 * t.channels[c].true_range_m) as f32);
        t.channels[c].spurious = true;
        t.channels[c].pavement = false;
        let a = score(&[(d, t)])?;
        assert_eq!((a.spurious_returns, a.spurious_returns_off_ground), (1, 1));
        assert_eq!(a.outlier_recall(), Some(1.0));
        assert_eq!(a.outlier_recall_off_ground(), Some(1.0));
        assert_eq!(a.pavement_returns, N_CHANNELS - 1);
        assert_eq!(a.pavement_false_outlier_rate(), Some(0.0));
        Ok(())
    }

    #[test]
    fn ratio_of_nothing_is_none() {
        assert_eq!(ratio(3, 0), None);
        assert_eq!(ratio(1, 4), Some(0.25));
    }
}
