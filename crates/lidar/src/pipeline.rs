//! The detection pipeline: partition → road model (iGPR profile or RANSAC plane) → road/obstacle
//! labels → curb candidates.
use crate::candidates::{self, CandidateParams, CurbPoint};
use crate::cloud::Point;
use crate::error::Result;
use crate::gp::GroundFit;
use crate::polar::Partition;
use crate::profile::{self, ProfileParams};
use crate::ransac::{self, RansacParams};

/// Which road model feeds the candidate selector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Per-segment iGPR road profile (the paper's method).
    Igpr,
    /// Single-plane RANSAC baseline.
    Ransac,
}

impl Method {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Igpr => "igpr",
            Method::Ransac => "ransac",
        }
    }
}

/// All detection parameters.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectParams {
    /// Road profile (partition, iGPR, physical check, obstacle threshold).
    pub profile: ProfileParams,
    /// RANSAC baseline.
    pub ransac: RansacParams,
    /// Candidate selector.
    pub candidates: CandidateParams,
}

impl DetectParams {
    /// Validate before any work.
    pub fn check(&self) -> Result<()> {
        self.profile.check()
    }
}

/// The result of one scan.
#[derive(Debug, Clone)]
pub struct Detection {
    /// Height of each point above the road model, metres.
    pub height_above: Vec<f32>,
    /// True for obstacle points, false for road.
    pub obstacle: Vec<bool>,
    /// Curb points.
    pub curbs: Vec<CurbPoint>,
    /// Segments whose own profile was reliable (iGPR; all for RANSAC).
    pub reliable_segments: usize,
    /// Total segments.
    pub segments: usize,
}

/// Detect curbs in one scan. `fit` is the ground-profile fit used by [`Method::Igpr`].
pub fn detect(
    points: &[Point],
    method: Method,
    p: &DetectParams,
    fit: &dyn GroundFit,
) -> Detection {
    let grid = &p.profile.grid;
    let part = Partition::new(grid, points);
    let (height_above, reliable) = match method {
        Method::Igpr => {
            let model = profile::fit_road(points, &part, &p.profile, fit);
            let r = model.reliable.iter().filter(|&&b| b).count();
            (profile::height_above(points, &part, &model), r)
        }
        Method::Ransac => {
            let pl = ransac::fit_plane(points, &p.ransac);
            let h = points
                .iter()
                .map(|q| match pl {
                    Some(pl) => q.z - pl.z(q.x as f64, q.y as f64) as f32,
                    None => q.z + p.profile.mount_height_m as f32,
                })
                .collect();
            (h, grid.azimuth_bins)
        }
    };
    let t = p.profile.obstacle_height_m as f32;
    let obstacle: Vec<bool> = height_above.iter().map(|&h| h > t).collect();
    let curbs = candidates::select(points, &part, grid, &height_above, &obstacle, &p.candidates);
    Detection {
        height_above,
        obstacle,
        curbs,
        reliable_segments: reliable,
        segments: grid.azimuth_bins,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::LaserTable;
    use crate::eval::{self, EvalParams};
    use crate::sim::{self, SensorModel, Truth};

    fn sensor() -> SensorModel {
        SensorModel {
            table: LaserTable::uniform(24, -24.0, -3.0),
            azimuth_step_deg: 0.4,
            ..SensorModel::default()
        }
    }

    fn truth_of(f: &sim::Frame) -> Truth {
        Truth {
            synthetic: true,
            scene: f.scene.kind,
            layout: f.scene.layout.clone(),
            curb_height_m: f.scene.curb_height_m,
            polylines: f.truth.clone(),
            visible: f.visible.clone(),
            seed: 0,
            points: f.points.len(),
        }
    }

    #[test]
    fn flat_road_with_one_straight_curb_yields_that_curb() {
        let sc = sim::flat_one_curb(5.0, 0.12, 1.73);
        let f = sim::scan(&sc, &sensor(), 11);
        let p = DetectParams::default();
        let fit = crate::profile::default_fit(&p.profile).unwrap();
        // iGPR must be nearly exact; the RANSAC plane (0.3 m tolerance) takes the raised sidewalk
        // among its inliers and tilts, so it only has to find the curb.
        for (m, share, prec) in [(Method::Igpr, 0.9, 0.9), (Method::Ransac, 0.7, 0.7)] {
            let d = detect(&f.points, m, &p, &*fit);
            assert!(d.curbs.len() >= 20, "{m:?}: {} curb points", d.curbs.len());
            // (Nearly) every detection lies on the curb line y = 5 m, on its face or top.
            let near: Vec<_> = d.curbs.iter().filter(|c| c.range_m < 40.0).collect();
            let on = near
                .iter()
                .filter(|c| {
                    (c.y - 5.0).abs() < 0.3
                        && c.height_above_road_m as f64 > p.profile.obstacle_height_m
                        && c.height_above_road_m < 0.14
                })
                .count();
            assert!(
                on as f64 >= share * near.len() as f64,
                "{m:?}: {on} of {} on the curb",
                near.len()
            );
            let s = eval::score_frame(&d.curbs, &truth_of(&f), &EvalParams::default());
            assert!(s.precision() > prec && s.recall() > 0.8, "{m:?}: {s:?}");
        }
    }

    #[test]
    fn crowned_hilly_road_breaks_ransac_not_igpr() {
        let mut sc = sim::flat_one_curb(6.0, 0.1, 1.73);
        // A road centred on the sensor, crowned 0.15 m, on a 0.4 m hill.
        sc.strips = vec![sim::Strip::Line {
            p: [0.0, 0.0],
            d: [1.0, 0.0],
            half_width: 6.0,
        }];
        sc.crown_m = 0.15;
        sc.hills = vec![[0.4, std::f64::consts::TAU / 60.0, 0.0, 0.0]];
        sim::level(&mut sc, 1.73);
        let f = sim::scan(&sc, &sensor(), 5);
        let t = truth_of(&f);
        let p = DetectParams::default();
        let fit = crate::profile::default_fit(&p.profile).unwrap();
        let ep = EvalParams::default();
        let fi = eval::score_frame(&detect(&f.points, Method::Igpr, &p, &*fit).curbs, &t, &ep);
        let fr = eval::score_frame(&detect(&f.points, Method::Ransac, &p, &*fit).curbs, &t, &ep);
        assert!(fi.f() > 0.8, "igpr {fi:?}");
        assert!(fi.f() > fr.f() + 0.2, "igpr {fi:?} ransac {fr:?}");
    }
}
