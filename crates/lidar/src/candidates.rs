//! Curb candidate selector (§3.3), layer by layer: obstacle points of one ring are clustered by
//! azimuth gap θ_thr (small clusters dropped); a cluster boundary point becomes a candidate when
//! enough road points lie on its other side (and it stands above them), its height above the road is within h_thr, and it
//! passes the distance filter (it is no farther than the first obstacles of its segment, so
//! returns from behind sidewalks and buildings are dropped) and no point higher than a barrier
//! stands beside it (the foot of a car, pedestrian, pole or wall).
use crate::cloud::{NO_RING, Point};
use crate::polar::{OUTSIDE, Partition, PolarGrid};

/// Candidate-selector parameters.
///
/// | Name | Default | Purpose |
/// |---|---|---|
/// | `cluster_gap_deg` | 1.0 | θ_thr: azimuth gap that ends a cluster |
/// | `min_cluster_points` | 3 | smaller clusters are dropped |
/// | `min_road_points` | 3 | road points needed beside a boundary |
/// | `road_window_deg` | 2.0 | … within this azimuth of it |
/// | `max_height_m` | 0.24 | h_thr: boundary height above road at most |
/// | `min_step_m` | 0.0 | boundary at least this above the road points beside it |
/// | `distance_margin_m` | 0.5 | distance filter slack beyond the first obstacles … |
/// | `distance_margin_per_m` | 0.03 | … plus this fraction of the range |
/// | `free_min_obstacles` | 2 | obstacle points that make a sector "blocked" |
/// | `free_min_height_m` | 0.0 | blocking obstacles at least this high (0.3 keeps curbs seen across a corner sidewalk, at a precision cost) |
/// | `free_max_height_m` | 2.0 | obstacles higher than this (canopies) do not block |
/// | `tall_height_m` | 1.2 | drop a boundary beside a point this high (cars, people, poles, walls; 0 = off) |
/// | `tall_radius_m` | 0.5 | … within one cell of this size |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CandidateParams {
    /// θ_thr, degrees.
    pub cluster_gap_deg: f64,
    /// Minimum cluster size, points.
    pub min_cluster_points: usize,
    /// Road points needed beside a boundary.
    pub min_road_points: usize,
    /// Azimuth window for those road points, degrees.
    pub road_window_deg: f64,
    /// h_thr, metres.
    pub max_height_m: f64,
    /// The boundary must stand this much above the road points beside it, metres.
    pub min_step_m: f64,
    /// Distance-filter slack, metres …
    pub distance_margin_m: f64,
    /// … plus this fraction of the candidate's range.
    pub distance_margin_per_m: f64,
    /// Obstacle points that block a sector.
    pub free_min_obstacles: usize,
    /// Blocking obstacles are at least this high above the road (taller than a curb), metres.
    pub free_min_height_m: f64,
    /// Blocking obstacles are at most this high above the road, metres.
    pub free_max_height_m: f64,
    /// A boundary with a point higher than this above the road next to it is dropped, metres
    /// (0 = off) …
    pub tall_height_m: f64,
    /// … within one cell of this size around it, metres.
    pub tall_radius_m: f64,
}

impl Default for CandidateParams {
    fn default() -> Self {
        CandidateParams {
            cluster_gap_deg: 1.0,
            min_cluster_points: 3,
            min_road_points: 3,
            road_window_deg: 2.0,
            max_height_m: 0.24,
            min_step_m: 0.0,
            distance_margin_m: 0.5,
            distance_margin_per_m: 0.03,
            free_min_obstacles: 2,
            free_min_height_m: 0.0,
            free_max_height_m: 2.0,
            tall_height_m: 1.2,
            tall_radius_m: 0.5,
        }
    }
}

/// One detected curb point (sensor frame, metres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurbPoint {
    /// Index into the scan's points.
    pub index: usize,
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Ring (0 = lowest beam).
    pub ring: u16,
    /// Horizontal range, metres.
    pub range_m: f32,
    /// Height above the road model, metres.
    pub height_above_road_m: f32,
}

/// Azimuth bins of the distance filter per partition segment (finer than the segments, so the
/// free range of a bin crossing a curb at a shallow angle stays close to that curb).
pub const FREE_SUBBINS: usize = 4;

fn free_bin(grid: &PolarGrid, az: f32) -> usize {
    let n = grid.azimuth_bins * FREE_SUBBINS;
    let t = (az as f64 + std::f64::consts::PI) / std::f64::consts::TAU;
    ((t * n as f64) as usize).min(n - 1)
}

/// Free range per azimuth bin ([`FREE_SUBBINS`] per segment): the nearest obstacle point of the
/// first radial sector holding enough low obstacles, metres (infinite when none).
pub fn free_range(
    grid: &PolarGrid,
    part: &Partition,
    height: &[f32],
    obstacle: &[bool],
    p: &CandidateParams,
) -> Vec<f32> {
    let nr = grid.n_radial();
    let nb = grid.azimuth_bins * FREE_SUBBINS;
    let mut count = vec![0u16; nb * nr];
    let mut nearest = vec![f32::INFINITY; nb * nr];
    for i in 0..obstacle.len() {
        let s = part.sector[i];
        let h = height[i] as f64;
        if obstacle[i] && s != OUTSIDE && h >= p.free_min_height_m && h <= p.free_max_height_m {
            let k = free_bin(grid, part.azimuth[i]) * nr + s as usize % nr;
            count[k] = count[k].saturating_add(1);
            nearest[k] = nearest[k].min(part.range[i]);
        }
    }
    (0..nb)
        .map(|b| {
            (0..nr)
                .find(|&n| count[b * nr + n] as usize >= p.free_min_obstacles)
                .map_or(f32::INFINITY, |n| nearest[b * nr + n])
        })
        .collect()
}

/// Cells (of `tall_radius_m`) holding a point higher above the road than `tall_height_m`: a
/// boundary under such a point is the foot of a car, pedestrian, pole, tree or wall seen by
/// the rings above, not a curb (barriers stay below that height).
struct TallMap {
    cell: f32,
    half: i32,
    occ: Vec<bool>,
}

impl TallMap {
    fn new(points: &[Point], height: &[f32], p: &CandidateParams) -> Self {
        let cell = p.tall_radius_m.max(0.05) as f32;
        let half = (80.0 / cell).ceil() as i32;
        let side = (2 * half + 1) as usize;
        let mut occ = vec![
            false;
            if p.tall_height_m > 0.0 {
                side * side
            } else {
                0
            }
        ];
        if !occ.is_empty() {
            for (q, &h) in points.iter().zip(height) {
                if h as f64 > p.tall_height_m
                    && let Some(k) = Self::idx(cell, half, q.x, q.y)
                {
                    occ[k] = true;
                }
            }
        }
        TallMap { cell, half, occ }
    }

    fn idx(cell: f32, half: i32, x: f32, y: f32) -> Option<usize> {
        let (i, j) = ((x / cell).floor() as i32, (y / cell).floor() as i32);
        if i.abs() > half || j.abs() > half {
            return None;
        }
        let side = 2 * half + 1;
        Some(((i + half) * side + (j + half)) as usize)
    }

    fn near(&self, x: f32, y: f32) -> bool {
        if self.occ.is_empty() {
            return false;
        }
        for dx in [-1.0, 0.0, 1.0] {
            for dy in [-1.0, 0.0, 1.0] {
                if let Some(k) =
                    Self::idx(self.cell, self.half, x + dx * self.cell, y + dy * self.cell)
                    && self.occ[k]
                {
                    return true;
                }
            }
        }
        false
    }
}

fn ang(a: f32, b: f32) -> f64 {
    let d = (a - b).abs() as f64;
    d.min(std::f64::consts::TAU - d)
}

/// Select curb points from a labelled scan (`height` above road and `obstacle` flag per point).
pub fn select(
    points: &[Point],
    part: &Partition,
    grid: &PolarGrid,
    height: &[f32],
    obstacle: &[bool],
    p: &CandidateParams,
) -> Vec<CurbPoint> {
    let free = free_range(grid, part, height, obstacle, p);
    let n_rings = points
        .iter()
        .filter(|q| q.ring != NO_RING)
        .map(|q| q.ring as usize + 1)
        .max()
        .unwrap_or(0);
    let mut rings: Vec<Vec<u32>> = vec![Vec::new(); n_rings];
    for (i, q) in points.iter().enumerate() {
        if q.ring != NO_RING {
            rings[q.ring as usize].push(i as u32);
        }
    }
    let tall = TallMap::new(points, height, p);
    let gap = p.cluster_gap_deg.to_radians();
    let win = p.road_window_deg.to_radians();
    let mut out = Vec::new();
    let mut keyed: Vec<(f32, u32)> = Vec::new();
    let mut gaps: Vec<f64> = Vec::new();
    for ring in &mut rings {
        // By azimuth, on (azimuth, index) pairs: a ring in scan order is one or two sorted
        // runs, which the stable sort merges in linear time (ties keep the file's order).
        keyed.clear();
        keyed.extend(ring.iter().map(|&i| (part.azimuth[i as usize], i)));
        keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
        ring.clear();
        ring.extend(keyed.iter().map(|k| k.1));
        let n = ring.len();
        let obs: Vec<usize> = (0..n).filter(|&k| obstacle[ring[k] as usize]).collect();
        if obs.is_empty() || obs.len() == n {
            continue;
        }
        // Start after the widest gap so no cluster straddles the ±π seam.
        let m = obs.len();
        // The azimuth gap after each obstacle point to the next one (the last to the first).
        gaps.clear();
        gaps.extend((0..m).map(|j| {
            let next = if j + 1 == m { 0 } else { j + 1 };
            ang(
                part.azimuth[ring[obs[j]] as usize],
                part.azimuth[ring[obs[next]] as usize],
            )
        }));
        let widest = (0..m)
            .max_by(|&a, &b| gaps[a].total_cmp(&gaps[b]))
            .unwrap_or(0);
        let mut clusters: Vec<(usize, usize, usize)> = Vec::new(); // (first pos, last pos, size)
        let wrap = |j: usize| if j >= m { j - m } else { j };
        let start = wrap(widest + 1);
        let mut cur = (obs[start], obs[start], 1usize);
        for t in 1..m {
            let j = wrap(start + t);
            let prev = wrap(start + t - 1);
            if gaps[prev] <= gap {
                cur.1 = obs[j];
                cur.2 += 1;
            } else {
                clusters.push(cur);
                cur = (obs[j], obs[j], 1);
            }
        }
        clusters.push(cur);
        // Enough road points on the other side, and the boundary stands above them: a curb is a
        // height step along the ring, not a change of label on an unchanged surface.
        let road_beside = |pos: usize, dir: isize| -> bool {
            let i0 = ring[pos] as usize;
            let a0 = part.azimuth[i0];
            let mut k = pos as isize;
            let mut zmax = f32::NEG_INFINITY;
            for _ in 0..p.min_road_points {
                k = (k + dir).rem_euclid(n as isize);
                let i = ring[k as usize] as usize;
                if obstacle[i] || ang(part.azimuth[i], a0) > win {
                    return false;
                }
                zmax = zmax.max(points[i].z);
            }
            (points[i0].z - zmax) as f64 >= p.min_step_m
        };
        for &(first, last, size) in &clusters {
            if size < p.min_cluster_points {
                continue;
            }
            for (pos, dir) in [(first, -1isize), (last, 1)] {
                let i = ring[pos] as usize;
                let h = height[i] as f64;
                if h > p.max_height_m || !road_beside(pos, dir) {
                    continue;
                }
                let b = free_bin(grid, part.azimuth[i]);
                let r = part.range[i];
                if r > free[b] + (p.distance_margin_m + p.distance_margin_per_m * r as f64) as f32 {
                    continue;
                }
                let q = &points[i];
                if tall.near(q.x, q.y) {
                    continue;
                }
                out.push(CurbPoint {
                    index: i,
                    x: q.x,
                    y: q.y,
                    z: q.z,
                    ring: q.ring,
                    range_m: part.range[i],
                    height_above_road_m: height[i],
                });
            }
        }
    }
    out
}
