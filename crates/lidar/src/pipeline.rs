//! The detection pipeline: partition → road model (iGPR profile or RANSAC plane) → road/obstacle
//! labels → curb candidates → curb chains.
use crate::candidates::{self, CandidateParams, CurbPoint};
use crate::chains::{self, ChainParams};
use crate::cloud::Point;
use crate::error::Result;
use crate::gp::GroundFit;
use crate::polar::{Floor, Partition};
use crate::profile::{self, ProfileParams};
use crate::ransac::{self, RansacParams};
use crate::sensor::{self, Mount, SensorKind};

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
    /// Curb chains across rings.
    pub chains: ChainParams,
}

impl DetectParams {
    /// Validate before any work.
    pub fn check(&self) -> Result<()> {
        self.profile.check().map_err(|e| match e {
            crate::Error::Config(e) => crate::Error::Config(e.within("profile")),
            other => other,
        })?;
        let bad = |name: &str, reason: &str| -> Result<()> {
            Err(curb_config::ConfigError::new(name, reason).into())
        };
        let c = &self.candidates;
        let positive: [(&'static str, f64); 5] = [
            ("candidates.cluster_gap_deg", c.cluster_gap_deg),
            ("candidates.road_window_deg", c.road_window_deg),
            ("candidates.max_height_m", c.max_height_m),
            ("candidates.free_max_height_m", c.free_max_height_m),
            ("candidates.tall_radius_m", c.tall_radius_m),
        ];
        for (name, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, "must be > 0");
            }
        }
        let non_negative: [(&'static str, f64); 8] = [
            ("candidates.min_step_m", c.min_step_m),
            ("candidates.ring_step_m", c.ring_step_m),
            ("candidates.ring_step_flat_m", c.ring_step_flat_m),
            ("candidates.ring_step_road_tol_m", c.ring_step_road_tol_m),
            ("candidates.distance_margin_m", c.distance_margin_m),
            ("candidates.distance_margin_per_m", c.distance_margin_per_m),
            ("candidates.free_min_height_m", c.free_min_height_m),
            ("candidates.tall_height_m", c.tall_height_m),
        ];
        for (name, v) in non_negative {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        for (name, v) in [
            ("candidates.cluster_gap_deg", c.cluster_gap_deg),
            ("candidates.road_window_deg", c.road_window_deg),
        ] {
            if v > 30.0 {
                return bad(name, "must be ≤ 30°");
            }
        }
        for (name, v) in [
            ("candidates.min_cluster_points", c.min_cluster_points),
            ("candidates.min_road_points", c.min_road_points),
            ("candidates.ring_step_points", c.ring_step_points),
        ] {
            if v == 0 {
                return bad(name, "must be at least 1");
            }
        }
        for (name, v) in [
            ("candidates.ring_step_points", c.ring_step_points),
            ("candidates.ring_step_face_points", c.ring_step_face_points),
        ] {
            if v > 10 {
                return bad(name, "must be at most 10");
            }
        }
        let ch = &self.chains;
        if !(ch.link_m > 0.0 && ch.link_m.is_finite()) {
            return bad("chains.link_m", "must be > 0");
        }
        for (name, v) in [
            ("chains.min_length_m", ch.min_length_m),
            ("chains.straight_length_m", ch.straight_length_m),
            ("chains.straight_width_m", ch.straight_width_m),
            ("chains.line_reach_m", ch.line_reach_m),
            ("chains.line_width_m", ch.line_width_m),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        for (name, v) in [
            ("chains.link_per_m", ch.link_per_m),
            ("chains.link_per_range_gap", ch.link_per_range_gap),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        if ch.min_points == 0 {
            return bad("chains.min_points", "must be at least 1");
        }
        if ch.ring_gap == 0 {
            return bad("chains.ring_gap", "must be at least 1");
        }
        let r = &self.ransac;
        if !(r.tolerance_m > 0.0 && r.tolerance_m.is_finite()) {
            return bad("ransac.tolerance_m", "must be > 0");
        }
        for (name, v) in [
            ("ransac.iterations", r.iterations),
            ("ransac.score_points", r.score_points),
        ] {
            if v == 0 {
                return bad(name, "must be at least 1");
            }
        }
        let f = &self.profile;
        for (name, v) in [
            ("profile.floor_margin_m", f.floor_margin_m),
            ("profile.floor_per_m", f.floor_per_m),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        Ok(())
    }

    /// These parameters for `kind`: the azimuth windows of the candidate selector (cluster gap
    /// θ_thr, road window) are at least 6 and 12 azimuth steps of that sensor, so a sparse
    /// sensor's neighbouring returns still fall within them.
    pub fn for_sensor(&self, kind: SensorKind) -> DetectParams {
        let mut p = self.clone();
        let step = kind.azimuth_step_deg();
        p.candidates.cluster_gap_deg = p.candidates.cluster_gap_deg.max(6.0 * step);
        p.candidates.road_window_deg = p.candidates.road_window_deg.max(12.0 * step);
        p
    }
}

/// The sensor model a scan is detected with: the one given, else the one its rings match
/// ([`SensorKind::detect`]). Every command that detects (`lidar detect`, `lidar eval`, `bench
/// lidar`) chooses it, and the parameters for it, here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorChoice {
    /// Named by the user.
    Given(SensorKind),
    /// Matched from the scan's rings.
    Detected(SensorKind),
    /// No model matched: the parameters stay as they are.
    Unknown,
}

impl SensorChoice {
    /// `given`, else the model the rings of `points` match.
    pub fn of(given: Option<SensorKind>, points: &[Point]) -> Self {
        match given {
            Some(k) => SensorChoice::Given(k),
            None => {
                SensorKind::detect(points).map_or(SensorChoice::Unknown, SensorChoice::Detected)
            }
        }
    }

    /// The model, when there is one.
    pub fn kind(self) -> Option<SensorKind> {
        match self {
            SensorChoice::Given(k) | SensorChoice::Detected(k) => Some(k),
            SensorChoice::Unknown => None,
        }
    }

    /// How it was chosen: `given`, `detected` or `unknown`.
    pub fn how(self) -> &'static str {
        match self {
            SensorChoice::Given(_) => "given",
            SensorChoice::Detected(_) => "detected",
            SensorChoice::Unknown => "unknown",
        }
    }

    /// `p` for this model ([`DetectParams::for_sensor`]; unchanged when unknown).
    pub fn params(self, p: &DetectParams) -> DetectParams {
        self.kind().map_or_else(|| p.clone(), |k| p.for_sensor(k))
    }
}

/// The mounting as given; what is `None` is estimated from the scan ([`sensor::estimate_mount`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MountSpec {
    /// Height above the road, metres.
    pub height_m: Option<f64>,
    /// Roll, degrees (see [`Mount::roll_deg`]).
    pub roll_deg: Option<f64>,
    /// Pitch, degrees (see [`Mount::pitch_deg`]).
    pub pitch_deg: Option<f64>,
}

/// Estimated tilts below this are not levelled, degrees: road grades, camber and the fit's
/// own noise give up to a few degrees, which the wheel contact height of each segment follows
/// instead ([`detect_on_slope`]); beyond it the sensor is taken to be mounted tilted.
pub const LEVEL_MIN_DEG: f64 = 3.0;

/// The mounting `spec` gives, estimated where it says nothing; the profile's
/// `mount_height_m` and a level mount when the ground cannot be fitted. Estimated tilts below
/// [`LEVEL_MIN_DEG`] count as level (their slope is kept in [`Mount::slope`]).
pub fn resolve_mount(points: &[Point], spec: &MountSpec, p: &DetectParams) -> Mount {
    let all_given = spec.height_m.is_some() && spec.roll_deg.is_some() && spec.pitch_deg.is_some();
    let est = if all_given {
        None
    } else {
        sensor::estimate_mount(points)
    };
    let small = |v: f64| if v.abs() < LEVEL_MIN_DEG { 0.0 } else { v };
    Mount {
        height_m: spec
            .height_m
            .or(est.map(|m| m.height_m))
            .unwrap_or(p.profile.mount_height_m),
        roll_deg: spec
            .roll_deg
            .or(est.map(|m| small(m.roll_deg)))
            .unwrap_or(0.0),
        pitch_deg: spec
            .pitch_deg
            .or(est.map(|m| small(m.pitch_deg)))
            .unwrap_or(0.0),
        ground_cells: est.map_or(0, |m| m.ground_cells),
        slope: [0.0, 0.0],
    }
    .with_residual_slope(
        est.as_ref()
            .filter(|_| spec.roll_deg.is_none() || spec.pitch_deg.is_none()),
    )
}

/// Detect curbs in a scan from any mounting: resolve the mounting ([`resolve_mount`]), level
/// the points when tilted, detect with the mount height found, and report the curb points in
/// the scan's own frame. Returns the detection and the mounting used.
pub fn detect_scan(
    points: &[Point],
    method: Method,
    p: &DetectParams,
    fit: &dyn GroundFit,
    spec: &MountSpec,
) -> (Detection, Mount) {
    let mount = resolve_mount(points, spec, p);
    let mut q = p.clone();
    q.profile.mount_height_m = mount.height_m;
    let mut d = if mount.tilt_deg() > 0.0 {
        let mut lv = points.to_vec();
        mount.level_points(&mut lv);
        detect(&lv, method, &q, fit)
    } else {
        detect_on_slope(points, method, &q, fit, mount.slope)
    };
    for c in &mut d.curbs {
        let o = &points[c.index];
        (c.x, c.y, c.z) = (o.x, o.y, o.z);
    }
    (d, mount)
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

/// Detect curbs in one level scan from a sensor `p.profile.mount_height_m` above the road.
/// `fit` is the ground-profile fit used by [`Method::Igpr`].
pub fn detect(
    points: &[Point],
    method: Method,
    p: &DetectParams,
    fit: &dyn GroundFit,
) -> Detection {
    detect_on_slope(points, method, p, fit, [0.0, 0.0])
}

/// [`detect`] with the ground at the vehicle sloping by `slope` (dz/dx, dz/dy).
pub fn detect_on_slope(
    points: &[Point],
    method: Method,
    p: &DetectParams,
    fit: &dyn GroundFit,
    slope: [f64; 2],
) -> Detection {
    let grid = &p.profile.grid;
    let floor = Floor {
        base_m: -(p.profile.mount_height_m + p.profile.floor_margin_m) as f32,
        per_m: p.profile.floor_per_m as f32,
    };
    let part = Partition::with_floor(grid, points, Some(floor));
    let (height_above, reliable) = match method {
        Method::Igpr => {
            let model = profile::fit_road(points, &part, &p.profile, fit, slope);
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
    let curbs = candidates::select(
        points,
        &part,
        grid,
        &height_above,
        &obstacle,
        &p.candidates,
        p.profile.mount_height_m,
    );
    let curbs = chains::keep_chains(&curbs, &p.chains);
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
    fn the_sensor_is_the_given_one_else_the_one_the_rings_match_and_sets_the_windows() {
        // Every VLP-16 laser's returns from a wall 20 m around.
        let points = sensor::laser_wall(&SensorKind::Vlp16.table(), 0.0);
        let p = DetectParams::default();
        let c = SensorChoice::of(None, &points);
        assert_eq!(c, SensorChoice::Detected(SensorKind::Vlp16));
        assert_eq!(c.how(), "detected");
        // 0.2° steps: the cluster gap and the road window widen to 6 and 12 steps.
        let q = c.params(&p);
        assert!((q.candidates.cluster_gap_deg - 1.2).abs() < 1e-9, "{q:?}");
        assert!((q.candidates.road_window_deg - 2.4).abs() < 1e-9, "{q:?}");
        assert_eq!(q.profile, p.profile);
        let g = SensorChoice::of(Some(SensorKind::Hdl64e), &points);
        assert_eq!((g.kind(), g.how()), (Some(SensorKind::Hdl64e), "given"));
        assert!((g.params(&p).candidates.cluster_gap_deg - 1.02).abs() < 1e-9);
        // Returns without rings match no model; the parameters stay as they are.
        let mut none = points.clone();
        for q in &mut none {
            q.ring = crate::cloud::NO_RING;
        }
        let u = SensorChoice::of(None, &none);
        assert_eq!((u, u.how()), (SensorChoice::Unknown, "unknown"));
        assert_eq!(u.params(&p), p);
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
            // (Nearly) every detection lies on the curb line y = 5 m, on its face or top: up to
            // the 12 cm top, and (for a ring step's first raised point, low on the face) not
            // below the road.
            let near: Vec<_> = d.curbs.iter().filter(|c| c.range_m < 40.0).collect();
            let on = near
                .iter()
                .filter(|c| {
                    (c.y - 5.0).abs() < 0.3
                        && c.height_above_road_m > -0.02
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

    #[test]
    fn spurious_returns_far_below_the_ground_do_not_break_the_road() {
        // KITTI holds returns at −20 to −30 m: as lowest points of their sectors they would
        // pull the road profile down; they stay out of the partition.
        let sc = sim::flat_one_curb(5.0, 0.12, 1.73);
        let f = sim::scan(&sc, &sensor(), 11);
        let mut pts = f.points.clone();
        for (k, p) in pts.iter_mut().enumerate() {
            if k % 40 == 0 && p.z < -1.5 {
                p.z = -25.0;
            }
        }
        let p = DetectParams::default();
        let fit = crate::profile::default_fit(&p.profile).unwrap();
        let ep = EvalParams::default();
        let clean = eval::score_frame(
            &detect(&f.points, Method::Igpr, &p, &*fit).curbs,
            &truth_of(&f),
            &ep,
        );
        let d = detect(&pts, Method::Igpr, &p, &*fit);
        let s = eval::score_frame(&d.curbs, &truth_of(&f), &ep);
        assert!(
            s.f() > clean.f() - 0.1 && s.precision() > 0.85,
            "{s:?} vs {clean:?}"
        );
        // Without the floor the same scan loses its road model.
        let mut q = p.clone();
        q.profile.floor_margin_m = 1e6;
        let bad = eval::score_frame(
            &detect(&pts, Method::Igpr, &q, &*fit).curbs,
            &truth_of(&f),
            &ep,
        );
        assert!(bad.f() < s.f(), "{bad:?} vs {s:?}");
    }
}
