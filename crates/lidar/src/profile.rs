//! Road profile model (§3.2): per azimuth segment, the lowest point of each sector gives a
//! (range, height) set; a Huber line anchored at the wheel contact point picks the initial
//! training set; iGPR (fixed θ) fits the profile; the physical check |z_CP − z_mount| ≤ l_g at the
//! contact range marks a segment reliable or undetermined; undetermined segments take the
//! heights of their nearest reliable neighbours on each side, interpolated in azimuth (with
//! reliable segments on one side only, the average of the nearest there); every point is then
//! labelled road or obstacle by its height above the model.
use rayon::prelude::*;

use crate::cloud::Point;
use crate::error::Result;
use crate::gp::{GroundFit, Igpr, IgprSettings};
use crate::polar::{OUTSIDE, Partition, PolarGrid};

/// Road-profile parameters.
///
/// | Name | Default | Purpose |
/// |---|---|---|
/// | `grid` | see [`PolarGrid::default`] | polar partition |
/// | `mount_height_m` | 1.73 | sensor height above the road at the wheels |
/// | `contact_range_m` | 2.7 | range of the wheel contact point |
/// | `l_g_m` | 0.06 | physical-check tolerance l_g |
/// | `init_tolerance_m` | 0.03 | initial set: residual to the running line at most this … |
/// | `init_grade` | 0.02 | … plus this per metre from the last accepted point |
/// | `init_range_m` | 20 | initial set: range at most this |
/// | `seed_window` | 5 | segments each side bounding the initial-set seed |
/// | `seed_envelope_m` | 0.04 | seed at most this above their lowest point at its range |
/// | `seed_grade` | 0.08 | seed window (l_g) growth per metre beyond the contact range: the steepest road slope the profile takes |
/// | `max_lift_m` | 0.03 | largest noise-bias correction (median residual) |
/// | `min_points` | 4 | fewer sector points → undetermined |
/// | `fill_min_neighbours` | 2 | reliable neighbours averaged to fill a sector when they all lie on one side |
/// | `fill_max_segments` | 30 | widest neighbour search, segments each side |
/// | `obstacle_height_m` | 0.035 | above the road by more → obstacle |
/// | `floor_margin_m` | 1.0 | points this far below the mount height … |
/// | `floor_per_m` | 0.1 | … plus this per metre of range are spurious, left out |
/// | `igpr` | [`IgprSettings::default`] | iGPR thresholds and θ |
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProfileParams {
    /// Polar partition.
    pub grid: PolarGrid,
    /// Sensor height above the road, metres.
    pub mount_height_m: f64,
    /// Horizontal range of the wheel contact point, metres.
    pub contact_range_m: f64,
    /// Physical-check tolerance l_g, metres.
    pub l_g_m: f64,
    /// Initial-set residual tolerance, metres.
    pub init_tolerance_m: f64,
    /// Initial-set maximum range, metres.
    pub init_range_m: f64,
    /// Initial-set tolerance growth per metre from the last accepted point.
    pub init_grade: f64,
    /// Segments on each side whose lowest points bound the seed of the initial set.
    pub seed_window: usize,
    /// The seed may be this far above that neighbourhood's lowest point, metres.
    pub seed_envelope_m: f64,
    /// Seed window growth per metre beyond the contact range: a cambered or graded road falls
    /// or rises this much per metre between the contact range and a segment's first return
    /// (beyond the sensor's blind circle), as the running line's slope may (±8 %).
    pub seed_grade: f64,
    /// Largest noise-bias correction of a segment's profile, metres.
    pub max_lift_m: f64,
    /// Minimum non-empty sectors for a segment fit.
    pub min_points: usize,
    /// Reliable neighbours averaged to fill an undetermined sector when no reliable segment lies
    /// within `fill_max_segments` on its other side.
    pub fill_min_neighbours: usize,
    /// Widest neighbour search, segments on each side.
    pub fill_max_segments: usize,
    /// Obstacle threshold above the road, metres.
    pub obstacle_height_m: f64,
    /// Returns lower than the road at the wheels by this much …, metres
    pub floor_margin_m: f64,
    /// … plus this per metre of range are spurious and left out of the road model.
    pub floor_per_m: f64,
    /// iGPR settings.
    pub igpr: IgprSettings,
}

impl Default for ProfileParams {
    fn default() -> Self {
        ProfileParams {
            grid: PolarGrid::default(),
            mount_height_m: 1.73,
            contact_range_m: 2.7,
            l_g_m: 0.06,
            init_tolerance_m: 0.03,
            init_range_m: 20.0,
            init_grade: 0.02,
            seed_window: 5,
            seed_envelope_m: 0.04,
            max_lift_m: 0.03,
            seed_grade: 0.08,
            min_points: 4,
            fill_min_neighbours: 2,
            fill_max_segments: 30,
            obstacle_height_m: 0.035,
            floor_margin_m: 1.0,
            floor_per_m: 0.1,
            igpr: IgprSettings::default(),
        }
    }
}

impl ProfileParams {
    /// Validate ranges before any work.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &str, reason: &str| -> Result<()> {
            Err(curb_config::ConfigError::new(name, reason).into())
        };
        let g = &self.grid;
        if g.radii_m.len() < 2 || g.radii_m.windows(2).any(|w| w[1] <= w[0]) || g.radii_m[0] < 0.0 {
            return bad(
                "grid.radii_m",
                "need at least 2 strictly ascending non-negative edges",
            );
        }
        if g.azimuth_bins < 4 {
            return bad("grid.azimuth_bins", "must be at least 4");
        }
        let t = &self.igpr.theta;
        for (name, v) in [
            ("mount_height_m", self.mount_height_m),
            ("l_g_m", self.l_g_m),
            ("obstacle_height_m", self.obstacle_height_m),
            ("igpr.theta.sigma_f", t.sigma_f),
            ("igpr.theta.length", t.length),
            ("igpr.theta.sigma_n", t.sigma_n),
            ("igpr.ls", self.igpr.ls),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, "must be > 0");
            }
        }
        if self.igpr.max_iter == 0 {
            return bad("igpr.max_iter", "must be ≥ 1");
        }
        Ok(())
    }
}

/// Road height per sector (at the sector's centre radius) and per-segment reliability.
#[derive(Debug, Clone)]
pub struct RoadModel {
    /// Grid the model lives on.
    pub grid: PolarGrid,
    /// Road height z (sensor frame, metres) per sector, `segment * n_radial + radial`.
    pub height: Vec<f32>,
    /// True for segments whose own profile passed the physical check.
    pub reliable: Vec<bool>,
}

impl RoadModel {
    /// Road height at range `r` (metres) in segment `seg`, linear between sector centres.
    pub fn height_at(&self, seg: usize, r: f32) -> f32 {
        let e = &self.grid.radii_m;
        let k = e.partition_point(|&v| v <= f64::from(r)).max(1) - 1;
        self.interpolate(seg, k.min(self.grid.n_radial() - 1), r)
    }

    /// [`RoadModel::height_at`] for a point whose sector (`segment * n_radial + radial`, as in
    /// [`Partition::sector`]) is known: the same value without searching for its radial bin.
    pub fn height_in(&self, sector: usize, r: f32) -> f32 {
        let nr = self.grid.n_radial();
        self.interpolate(sector / nr, sector % nr, r)
    }

    /// Linear interpolation between the centres around range `r`, which lies in radial bin `k`
    /// (or beyond the grid, clamped) of segment `seg`.
    fn interpolate(&self, seg: usize, k: usize, r: f32) -> f32 {
        let nr = self.grid.n_radial();
        let piece = Piece::between(&self.grid, &self.height[seg * nr..(seg + 1) * nr], k, r);
        piece.at(r)
    }

    /// The profile as straight pieces between sector centres, for evaluating it at many
    /// points ([`ProfilePieces::at`] gives what [`RoadModel::height_in`] gives).
    pub fn pieces(&self) -> ProfilePieces {
        let nr = self.grid.n_radial();
        let mut sectors = Vec::with_capacity(self.grid.azimuth_bins * nr);
        for seg in 0..self.grid.azimuth_bins {
            let h = &self.height[seg * nr..(seg + 1) * nr];
            let pieces: Vec<Piece> = (0..=nr)
                .map(|j| Piece::interval(&self.grid, h, j))
                .collect();
            sectors.extend((0..nr).map(|k| SectorPieces {
                centre: self.grid.centre(k),
                pieces: [pieces[k], pieces[k + 1]],
            }));
        }
        ProfilePieces { sectors }
    }
}

/// One straight piece of a segment's profile: `h0 + slope · (r − r0)`, metres.
#[derive(Debug, Clone, Copy)]
struct Piece {
    r0: f32,
    h0: f32,
    slope: f32,
}

impl Piece {
    /// Interval `j` of a segment with heights `h` at the sector centres: 0 is before the first
    /// centre and `nr` after the last (both flat), `j` in between runs from centre `j − 1` to
    /// centre `j`.
    fn interval(grid: &PolarGrid, h: &[f32], j: usize) -> Piece {
        let nr = h.len();
        if j == 0 || j >= nr {
            let v = if j == 0 { h[0] } else { h[nr - 1] };
            return Piece {
                r0: 0.0,
                h0: v,
                slope: 0.0,
            };
        }
        let (c0, c1) = (grid.centre(j - 1), grid.centre(j));
        Piece {
            r0: c0 as f32,
            h0: h[j - 1],
            slope: ((f64::from(h[j]) - f64::from(h[j - 1])) / (c1 - c0)) as f32,
        }
    }

    /// The piece holding range `r` of radial bin `k`.
    fn between(grid: &PolarGrid, h: &[f32], k: usize, r: f32) -> Piece {
        Piece::interval(grid, h, Piece::index(k, r, grid.centre(k)))
    }

    /// The interval holding range `r` of radial bin `k`, whose centre is `centre_k`: the one
    /// ending at that centre below it, the one starting there from it on.
    fn index(k: usize, r: f32, centre_k: f64) -> usize {
        k + usize::from(f64::from(r) >= centre_k)
    }

    fn at(self, r: f32) -> f32 {
        self.h0 + self.slope * (r - self.r0)
    }
}

/// A road model's profile pieces, built once ([`RoadModel::pieces`]) to evaluate the road
/// height under many points.
#[derive(Debug, Clone)]
pub struct ProfilePieces {
    /// By sector id: no division by the radial count for each point.
    sectors: Vec<SectorPieces>,
}

/// The two pieces a sector's points can fall on: the one ending at its centre and the one
/// starting there.
#[derive(Debug, Clone, Copy)]
struct SectorPieces {
    /// The sector's centre radius, metres.
    centre: f64,
    pieces: [Piece; 2],
}

impl ProfilePieces {
    /// Road height at range `r` (metres) of a point in `sector` (`segment * n_radial +
    /// radial`), as [`RoadModel::height_in`].
    pub fn at(&self, sector: usize, r: f32) -> f32 {
        let s = &self.sectors[sector];
        s.pieces[Piece::index(0, r, s.centre)].at(r)
    }
}

/// Huber-loss line z = k r + b by iteratively reweighted least squares, with per-point weights.
pub fn huber_line(r: &[f64], z: &[f64], w: &[f64], delta: f64) -> (f64, f64) {
    let (mut k, mut b) = (0.0, 0.0);
    let mut rw = w.to_vec();
    for it in 0..12 {
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..r.len() {
            let ww = rw[i];
            sw += ww;
            sx += ww * r[i];
            sy += ww * z[i];
            sxx += ww * r[i] * r[i];
            sxy += ww * r[i] * z[i];
        }
        let det = sw * sxx - sx * sx;
        if sw <= 0.0 {
            break;
        }
        if det.abs() < 1e-12 {
            k = 0.0;
            b = sy / sw;
        } else {
            k = (sw * sxy - sx * sy) / det;
            b = (sy - k * sx) / sw;
        }
        if it == 11 {
            break;
        }
        for i in 0..r.len() {
            let e = (k * r[i] + b - z[i]).abs();
            rw[i] = w[i] * if e <= delta { 1.0 } else { delta / e };
        }
    }
    (k, b)
}

/// Fit one segment: `Some(heights at sector centres)` when it passes the physical check.
#[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
fn fit_segment(
    seg: usize,
    points: &[Point],
    part: &Partition,
    p: &ProfileParams,
    fit: &dyn GroundFit,
    centres: &[f64],
    envelope: &[f32],
    z_cp: f64,
) -> Option<Vec<f32>> {
    let nr = p.grid.n_radial();
    let (mut r, mut z, mut env) = (
        Vec::with_capacity(nr),
        Vec::with_capacity(nr),
        Vec::with_capacity(nr),
    );
    for n in 0..nr {
        let l = part.lowest[seg * nr + n];
        if l != OUTSIDE {
            r.push(part.range[l as usize] as f64);
            z.push(points[l as usize].z as f64);
            env.push(envelope[seg * nr + n] as f64);
        }
    }
    if r.len() < p.min_points {
        return None;
    }
    // The vehicle stands on the road: grow the initial set outward from the wheel contact point.
    // The first point must pass the physical check's window around the mount height, the next
    // ones a running least-squares line through the accepted points; growth stops at the first
    // point off the line (a curb, a car), so a raised sidewalk covering most of a sideways
    // segment cannot pull the set off the road.
    // The contact point enters the running line as one soft point (when the seed lies within
    // l_g of it; see below), which keeps the slope of a line through two close points from
    // running away; the slope stays within ±8 % (the sensor frame is the vehicle's, which sits
    // on the road).
    let rc = p.contact_range_m;
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (1.0, rc, z_cp, rc * rc, rc * z_cp);
    let line_of = |sw: f64, sx: f64, sy: f64, sxx: f64, sxy: f64| {
        let det = sw * sxx - sx * sx;
        if det.abs() < 1e-9 {
            (0.0, sy / sw)
        } else {
            let k = ((sw * sxy - sx * sy) / det).clamp(-0.08, 0.08);
            (k, (sy - k * sx) / sw)
        }
    };
    let mut first_z = 0.0;
    let mut init = vec![false; r.len()];
    let (mut accepted, mut last_r) = (0usize, p.contact_range_m);
    for i in 0..r.len() {
        if r[i] > p.init_range_m {
            break;
        }
        let dr = (r[i] - last_r).max(0.0);
        let ok = match accepted {
            // The seed is also among the lowest points of the neighbouring segments at its
            // range, so a segment that sees only a raised sidewalk does not seed on it.
            0 => {
                (z[i] - z_cp).abs() <= p.l_g_m + p.seed_grade * dr
                    && z[i] <= env[i] + p.seed_envelope_m
            }
            1 => (z[i] - first_z).abs() <= p.init_tolerance_m + 0.08 * dr,
            _ => {
                let (k, b) = line_of(sw, sx, sy, sxx, sxy);
                (z[i] - (k * r[i] + b)).abs() <= p.init_tolerance_m + p.init_grade * dr
            }
        };
        if ok {
            if accepted == 0 {
                first_z = z[i];
                // A seed beyond l_g of the contact height: that height is off here (a plane
                // estimate under a cambered road), and as a soft point it would tilt the line
                // toward itself and pass the physical check by construction. The line then
                // follows the returns alone, and the check decides.
                if (z[i] - z_cp).abs() > p.l_g_m {
                    (sw, sx, sy, sxx, sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
                }
            }
            init[i] = true;
            accepted += 1;
            last_r = r[i];
            sw += 1.0;
            sx += r[i];
            sy += z[i];
            sxx += r[i] * r[i];
            sxy += r[i] * z[i];
        } else if accepted >= 3 {
            break;
        }
    }
    if accepted < 2 {
        return None;
    }
    // The trend under the GP: a Huber-loss line (eq. 15) through the initial set.
    let (ti_r, ti_z): (Vec<f64>, Vec<f64>) = (0..r.len())
        .filter(|&i| init[i])
        .map(|i| (r[i], z[i]))
        .unzip();
    let (k, b) = {
        let (k0, b0) = line_of(sw, sx, sy, sxx, sxy);
        if ti_r.len() >= 3 {
            let (k, b) = huber_line(&ti_r, &ti_z, &vec![1.0; ti_r.len()], 0.02);
            if k.abs() <= 0.08 { (k, b) } else { (k0, b0) }
        } else {
            (k0, b0)
        }
    };
    let line = |x: f64| k * x + b;
    let res: Vec<f64> = r.iter().zip(&z).map(|(&x, &y)| y - line(x)).collect();
    let mut q = centres.to_vec();
    q.push(p.contact_range_m);
    let mut out = vec![0.0; q.len()];
    let inl = fit.fit_predict(&r, &res, &init, &q, &mut out)?;
    let hcp = out[nr] + line(p.contact_range_m);
    if (hcp - z_cp).abs() > p.l_g_m {
        return None;
    }
    // Beyond the last inlier (plus l_e) continue the profile's own slope over its last 4 m
    // (within ±8 %) instead of the initial set's trend line, which may come from far nearer.
    let rmax = r
        .iter()
        .zip(&inl)
        .filter(|(_, i)| **i)
        .map(|(x, _)| *x)
        .fold(f64::MIN, f64::max)
        + p.igpr.l_e;
    let h: Vec<f64> = (0..nr).map(|n| out[n] + line(centres[n])).collect();
    let hold = (0..nr).rev().find(|&n| centres[n] <= rmax);
    let tail = hold.map(|e| {
        let s = (0..e)
            .rev()
            .find(|&n| centres[e] - centres[n] >= 4.0)
            .unwrap_or(0);
        let k = if e > s {
            ((h[e] - h[s]) / (centres[e] - centres[s])).clamp(-0.08, 0.08)
        } else {
            0.0
        };
        (e, k)
    });
    Some(
        (0..nr)
            .map(|n| match tail {
                Some((e, k)) if n > e => (h[e] + k * (centres[n] - centres[e])) as f32,
                _ => h[n] as f32,
            })
            .collect(),
    )
}

/// Fit the road model of a partitioned scan with `fit` (iGPR by default). `slope` is the
/// ground plane's dz/dx and dz/dy at the vehicle (a slightly tilted mount, a road grade): the
/// wheel contact height of each segment is −mount height plus that slope at the contact range.
pub fn fit_road(
    points: &[Point],
    part: &Partition,
    p: &ProfileParams,
    fit: &dyn GroundFit,
    slope: [f64; 2],
) -> RoadModel {
    let nr = p.grid.n_radial();
    let na = p.grid.azimuth_bins;
    let z_cp: Vec<f64> = (0..na)
        .map(|s| {
            let az = -std::f64::consts::PI + (s as f64 + 0.5) * std::f64::consts::TAU / na as f64;
            -p.mount_height_m + p.contact_range_m * (slope[0] * az.cos() + slope[1] * az.sin())
        })
        .collect();
    let centres: Vec<f64> = (0..nr).map(|n| p.grid.centre(n)).collect();
    // Lowest height per sector over ±`seed_window` segments (only where seeds can occur).
    let low: Vec<f32> = part
        .lowest
        .iter()
        .map(|&l| {
            if l == OUTSIDE {
                f32::INFINITY
            } else {
                points[l as usize].z
            }
        })
        .collect();
    let near = centres.iter().filter(|&&c| c <= p.init_range_m).count();
    let w = p.seed_window.min(na / 2);
    let mut envelope = vec![f32::INFINITY; na * nr];
    for s in 0..na {
        for n in 0..near {
            let mut m = f32::INFINITY;
            for d in 0..=2 * w {
                let t = (s + na + d - w) % na;
                m = m.min(low[t * nr + n]);
            }
            envelope[s * nr + n] = m;
        }
    }
    let segs: Vec<Option<Vec<f32>>> = (0..na)
        .into_par_iter()
        .with_min_len(8)
        .map(|s| fit_segment(s, points, part, p, fit, &centres, &envelope, z_cp[s]))
        .collect();
    let reliable: Vec<bool> = segs.iter().map(Option::is_some).collect();
    let mut height = vec![0f32; na * nr];
    for (s, h) in segs.iter().enumerate() {
        if let Some(h) = h {
            height[s * nr..(s + 1) * nr].copy_from_slice(h);
        }
    }
    let mut donors = Vec::new();
    let reach = p.fill_max_segments.min(na / 2);
    for s in (0..na).filter(|&s| !reliable[s]) {
        let flat = z_cp[s] as f32;
        // The road varies smoothly with azimuth (cross slope, crown): between the nearest
        // reliable segment on each side, linearly in azimuth. Averaging the nearest two when
        // both lie on one side would carry that side's height across (a crowned road falls
        // either way from the vehicle).
        let after = (1..=reach).find(|&d| reliable[(s + d) % na]);
        let before = (1..=reach).find(|&d| reliable[(s + na - d) % na]);
        if let (Some(a), Some(b)) = (after, before) {
            let (ta, tb) = ((s + a) % na, (s + na - b) % na);
            let wa = b as f32 / (a + b) as f32;
            for n in 0..nr {
                height[s * nr + n] = wa * height[ta * nr + n] + (1.0 - wa) * height[tb * nr + n];
            }
            continue;
        }
        // Reliable segments on one side only: the nearest, until enough are found (the same
        // for every radial bin).
        donors.clear();
        for d in 1..=reach {
            for t in [(s + d) % na, (s + na - d) % na] {
                if reliable[t] {
                    donors.push(t);
                }
            }
            if donors.len() >= p.fill_min_neighbours {
                break;
            }
        }
        for n in 0..nr {
            let mut sum = 0f32;
            for &t in &donors {
                sum += height[t * nr + n];
            }
            height[s * nr + n] = if donors.is_empty() {
                flat
            } else {
                sum / donors.len() as f32
            };
        }
    }
    lift(points, part, p, &mut height);
    RoadModel {
        grid: p.grid.clone(),
        height,
        reliable,
    }
}

/// Lowest points sit below the surface by the noise (the minimum of many returns): raise each
/// segment by the median residual of the points near its profile (at most `max_lift_m`).
fn lift(points: &[Point], part: &Partition, p: &ProfileParams, height: &mut [f32]) {
    const BINS: usize = 40;
    const LO: f32 = -0.02;
    const STEP: f32 = 0.0015;
    let nr = p.grid.n_radial();
    let na = p.grid.azimuth_bins;
    let mut hist = vec![0u32; na * BINS];
    let pieces = RoadModel {
        grid: p.grid.clone(),
        height: height.to_vec(),
        reliable: Vec::new(),
    }
    .pieces();
    for (i, q) in points.iter().enumerate() {
        let s = part.sector[i];
        if s == OUTSIDE {
            continue;
        }
        let seg = s as usize / nr;
        let e = q.z - pieces.at(s as usize, part.range[i]);
        // The bin ⌊v⌋ when 0 ≤ v < BINS (NaN in none), by truncation: no libm `floorf` call.
        let v = (e - LO) / STEP;
        if v >= 0.0 && v < BINS as f32 {
            hist[seg * BINS + v as usize] += 1;
        }
    }
    for seg in 0..na {
        let h = &hist[seg * BINS..(seg + 1) * BINS];
        let total: u32 = h.iter().sum();
        if total < 20 {
            continue;
        }
        let mut acc = 0;
        let med = h.iter().position(|&c| {
            acc += c;
            acc * 2 >= total
        });
        if let Some(b) = med {
            let off = (LO + (b as f32 + 0.5) * STEP).clamp(0.0, p.max_lift_m as f32);
            for v in &mut height[seg * nr..(seg + 1) * nr] {
                *v += off;
            }
        }
    }
}

/// The ground fit the parameters ask for: curb-gp's iGPR with θ and thresholds from `igpr`.
pub fn default_fit(p: &ProfileParams) -> Result<Box<dyn GroundFit>> {
    Ok(Box::new(Igpr::new(&p.igpr)?))
}

/// Height of every point above the road model, metres.
pub fn height_above(points: &[Point], part: &Partition, model: &RoadModel) -> Vec<f32> {
    let pieces = model.pieces();
    points
        .par_iter()
        .with_min_len(4096)
        .zip(part.range.par_iter().zip(part.azimuth.par_iter()))
        .zip(part.sector.par_iter())
        .map(|((pt, (&r, &az)), &s)| {
            let h = if s == OUTSIDE {
                model.height_at(model.grid.segment_of(az), r)
            } else {
                pieces.at(s as usize, r)
            };
            pt.z - h
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_line_ignores_outliers() {
        let r: Vec<f64> = (0..20).map(|i| i as f64).collect();
        let mut z: Vec<f64> = r.iter().map(|x| 0.02 * x - 1.7).collect();
        z[5] += 1.0;
        z[12] += 0.8;
        let (k, b) = huber_line(&r, &z, &[1.0; 20], 0.05);
        assert!(
            (k - 0.02).abs() < 0.003 && (b + 1.7).abs() < 0.02,
            "{k} {b}"
        );
    }

    /// Returns along azimuth 0 from `r0` to 20 m, every 5 cm, at heights `z(r)` (a few
    /// centimetres to either side, so every sector of the segment holds some).
    fn ray_returns(r0: f64, z: impl Fn(f64) -> f64) -> Vec<Point> {
        ray_returns_at(0.0, r0, z)
    }

    /// [`ray_returns`] along azimuth `az` (radians).
    fn ray_returns_at(az: f64, r0: f64, z: impl Fn(f64) -> f64) -> Vec<Point> {
        let n = ((20.0 - r0) / 0.05) as usize;
        let (sa, ca) = az.sin_cos();
        (0..n)
            .flat_map(|k| {
                let r = r0 + 0.05 * k as f64;
                [-0.03, 0.03].map(|t| Point {
                    x: (r * ca - t * sa) as f32,
                    y: (r * sa + t * ca) as f32,
                    z: z(r) as f32,
                    intensity: 0.0,
                    ring: 0,
                })
            })
            .collect()
    }

    #[test]
    fn a_segment_without_a_profile_takes_its_neighbours_interpolated_in_azimuth() {
        // Reliable roads 2 segments after and 8 segments before an empty one, 10 cm apart (a
        // crowned road falling away on one side; farther apart than the seed windows, so each
        // seeds on its own): 4/5 of the way to the nearer one.
        let p = ProfileParams::default();
        let step = std::f64::consts::TAU / p.grid.azimuth_bins as f64;
        let seg = p.grid.segment_of(0.0);
        let centre = |s: usize| -std::f64::consts::PI + (s as f64 + 0.5) * step;
        let mut points = ray_returns_at(centre(seg + 2), 4.0, |_| -1.68);
        points.extend(ray_returns_at(centre(seg - 8), 4.0, |_| -1.78));
        let part = Partition::new(&p.grid, &points);
        let fit = default_fit(&p).unwrap();
        let m = fit_road(&points, &part, &p, &*fit, [0.0, 0.0]);
        assert!(m.reliable[seg + 2] && m.reliable[seg - 8] && !m.reliable[seg]);
        for r in [5.0, 10.0, 15.0] {
            let (a, b) = (m.height_at(seg + 2, r), m.height_at(seg - 8, r));
            let h = m.height_at(seg, r);
            let want = 0.8 * a + 0.2 * b;
            // (The donors are lifted by their median residual after the fill, here under 1 mm.)
            assert!(
                (h - want).abs() < 1e-3,
                "{r} m: {h} against {want} ({a}, {b})"
            );
            assert!(
                (a + 1.68).abs() < 0.01 && (b + 1.78).abs() < 0.01,
                "{a} {b}"
            );
        }
    }

    /// The profile of the segment holding azimuth 0 fitted to `points`, and whether it was
    /// reliable.
    fn profile_ahead(points: &[Point]) -> (RoadModel, usize) {
        let p = ProfileParams::default();
        let part = Partition::new(&p.grid, points);
        let fit = default_fit(&p).unwrap();
        let model = fit_road(points, &part, &p, &*fit, [0.0, 0.0]);
        let seg = p.grid.segment_of(0.0);
        (model, seg)
    }

    #[test]
    fn a_road_first_seen_beyond_the_blind_circle_is_followed_down_its_camber() {
        // Falling 7 % from the wheels (−1.73 m at the contact range), first seen at 4.3 m:
        // 11 cm below the contact height, within the seed window that grows 8 % a metre.
        let z = |r: f64| -1.73 - 0.07 * (r - 2.7);
        let (m, seg) = profile_ahead(&ray_returns(4.3, z));
        assert!(m.reliable[seg]);
        for r in [4.5, 6.0, 8.0] {
            let h = f64::from(m.height_at(seg, r as f32));
            assert!((h - z(r)).abs() < 0.03, "{r} m: {h} against {}", z(r));
        }
    }

    #[test]
    fn a_surface_that_does_not_come_back_to_the_contact_height_is_not_the_road() {
        // Level, 15 cm above the contact height (a sidewalk beside the vehicle, seen from
        // 4.3 m): the seed window takes it, but the contact point does not pull the line down
        // to itself, so the profile misses the contact height and the segment is unreliable.
        let (m, seg) = profile_ahead(&ray_returns(4.3, |_| -1.58));
        assert!(!m.reliable[seg]);
    }

    #[test]
    fn check_rejects_bad_grid() {
        let mut p = ProfileParams::default();
        assert!(p.check().is_ok());
        p.grid.radii_m = vec![5.0, 3.0];
        assert!(p.check().is_err());
    }

    #[test]
    fn the_profile_is_linear_between_sector_centres_and_flat_beyond() {
        let grid = PolarGrid::default();
        let nr = grid.n_radial();
        let height: Vec<f32> = (0..grid.n_sectors())
            .map(|i| -1.73 + 0.01 * ((i * 37) % 11) as f32 - 0.002 * (i % nr) as f32)
            .collect();
        let m = RoadModel {
            grid: grid.clone(),
            height,
            reliable: Vec::new(),
        };
        let pieces = m.pieces();
        let seg = 17;
        let h = |n: usize| m.height[seg * nr + n];
        for k in 0..nr {
            let (e0, e1) = (grid.radii_m[k], grid.radii_m[k + 1]);
            for t in 0..=20 {
                let r = (e0 + (e1 - e0) * t as f64 / 20.0).min(e1 - 1e-4) as f32;
                let got = m.height_in(seg * nr + k, r);
                assert_eq!(got, pieces.at(seg * nr + k, r), "sector {k} r {r}");
                assert_eq!(got, m.height_at(seg, r), "sector {k} r {r}");
                // Between the two centres around r, on their straight line.
                let c = |n: usize| grid.centre(n);
                let want = if f64::from(r) <= c(0) {
                    h(0)
                } else if f64::from(r) >= c(nr - 1) {
                    h(nr - 1)
                } else {
                    let a = (0..nr - 1).rfind(|&n| c(n) <= f64::from(r)).unwrap_or(0);
                    let u = (f64::from(r) - c(a)) / (c(a + 1) - c(a));
                    (f64::from(h(a)) + u * (f64::from(h(a + 1)) - f64::from(h(a)))) as f32
                };
                assert!(
                    (got - want).abs() < 1e-5,
                    "sector {k} r {r}: {got} against {want}"
                );
            }
        }
        // Beyond the grid the last centre's height holds.
        assert_eq!(m.height_at(seg, 500.0), h(nr - 1));
        assert_eq!(m.height_at(seg, 0.5), h(0));
    }
}
