//! Curb candidate selector (§3.3), layer by layer: obstacle points of one ring are clustered by
//! azimuth gap θ_thr (small clusters dropped); a cluster boundary point becomes a candidate when
//! enough road points lie on its other side (and it stands above them), its height above the road is within h_thr, and it
//! passes the distance filter (it is no farther than the first obstacles of its segment, so
//! returns from behind sidewalks and buildings are dropped) and no point higher than a barrier
//! stands beside it (the foot of a car, pedestrian, pole or wall).
//!
//! A second test along the same ring finds the curbs that the labels miss where the road model
//! is a few centimetres off (a sidewalk beside the vehicle that the profile follows, a cambered
//! road): a *ring step*, where the points on one side lie on the road and those from this point
//! on stand a curb higher, both sides flat. It compares heights above the model across a few
//! centimetres of ring, so an error of the model common to both sides cancels, and a surface
//! that only drifts across the obstacle threshold is no step.
use crate::cloud::{NO_RING, Point};
use crate::polar::{OUTSIDE, Partition, PolarGrid, floor_i32};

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
/// | `tall_radius_m` | 0.75 | … within this horizontal distance, metres |
/// | `ring_step_m` | 0.05 | ring step: the raised side at least this above the road side (0 = off) |
/// | `ring_step_points` | 3 | … points on each side, whose median heights are compared |
/// | `ring_step_face_points` | 4 | … at most this many points (on the curb face) between the sides |
/// | `ring_step_flat_m` | 0.05 | … each side flat within this (a curb top, not a slope or a wall) |
/// | `ring_step_road_tol_m` | 0.10 | … the road side within this of the road model |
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
    /// … within this horizontal distance of it, metres.
    pub tall_radius_m: f64,
    /// Ring step: the median height of the raised side above that of the road side, at least,
    /// metres (0 = no ring-step test).
    pub ring_step_m: f64,
    /// Points on each side of a ring step.
    pub ring_step_points: usize,
    /// Points allowed between the two sides (returns from the curb face), at most.
    pub ring_step_face_points: usize,
    /// Each side's heights lie within this of each other, metres.
    pub ring_step_flat_m: f64,
    /// The road side's median height lies within this of the road model, metres.
    pub ring_step_road_tol_m: f64,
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
            tall_radius_m: 0.75,
            ring_step_m: 0.05,
            ring_step_points: 3,
            ring_step_face_points: 4,
            ring_step_flat_m: 0.05,
            ring_step_road_tol_m: 0.10,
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

/// The points higher above the road than `tall_height_m`, binned in square cells of
/// `tall_radius_m`, to find whether one lies within `tall_radius_m` of a boundary: a boundary
/// under such a point is the foot of a car, pedestrian, pole, tree or wall seen by the rings
/// above, not a curb (barriers stay below that height).
struct TallMap {
    cell: f32,
    half: i32,
    /// Per cell, the range of `xy` holding its tall points (`start[k]..start[k + 1]`).
    start: Vec<u32>,
    /// Tall points' horizontal positions, metres, by cell.
    xy: Vec<[f32; 2]>,
}

impl TallMap {
    fn new(points: &[Point], height: &[f32], p: &CandidateParams) -> Self {
        let cell = p.tall_radius_m.max(0.05) as f32;
        let half = (80.0 / cell).ceil() as i32;
        let side = (2 * half + 1) as usize;
        let mut map = TallMap {
            cell,
            half,
            start: Vec::new(),
            xy: Vec::new(),
        };
        if p.tall_height_m <= 0.0 {
            return map;
        }
        let tall: Vec<(usize, [f32; 2])> = points
            .iter()
            .zip(height)
            .filter(|(_, h)| f64::from(**h) > p.tall_height_m)
            .filter_map(|(q, _)| map.idx(q.x, q.y).map(|k| (k, [q.x, q.y])))
            .collect();
        // Counting sort by cell.
        let mut start = vec![0u32; side * side + 1];
        for &(k, _) in &tall {
            start[k + 1] += 1;
        }
        for k in 0..side * side {
            start[k + 1] += start[k];
        }
        let mut next = start.clone();
        let mut xy = vec![[0.0f32; 2]; tall.len()];
        for (k, v) in tall {
            xy[next[k] as usize] = v;
            next[k] += 1;
        }
        map.start = start;
        map.xy = xy;
        map
    }

    fn idx(&self, x: f32, y: f32) -> Option<usize> {
        let (i, j) = (floor_i32(x / self.cell), floor_i32(y / self.cell));
        if i.abs() > self.half || j.abs() > self.half {
            return None;
        }
        let side = 2 * self.half + 1;
        Some(((i + self.half) * side + (j + self.half)) as usize)
    }

    /// Whether a tall point lies within `tall_radius_m` of (x, y) (horizontally).
    fn near(&self, x: f32, y: f32) -> bool {
        if self.xy.is_empty() {
            return false;
        }
        let r2 = f64::from(self.cell).powi(2);
        for dx in [-1.0, 0.0, 1.0] {
            for dy in [-1.0, 0.0, 1.0] {
                let Some(k) = self.idx(x + dx * self.cell, y + dy * self.cell) else {
                    continue;
                };
                let cell = &self.xy[self.start[k] as usize..self.start[k + 1] as usize];
                if cell
                    .iter()
                    .any(|&[tx, ty]| f64::from(tx - x).powi(2) + f64::from(ty - y).powi(2) <= r2)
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

/// A ring step's sides reach at most this far from the point tested (horizontally), metres,
/// or farther at long range ([`ring_step_reach_per_m`]).
const STEP_REACH_M: f32 = 0.8;

/// One ring sorted by azimuth (`ring`: indices into the scan), with what a ring-step side needs
/// to know of its points.
struct RingView<'a> {
    ring: &'a [u32],
    points: &'a [Point],
    part: &'a Partition,
    /// Azimuth window, radians.
    win: f64,
    /// The sides reach at least this far per metre of the tested point's range (see
    /// [`ring_step_reach_per_m`]).
    reach_per_m: f64,
}

impl RingView<'_> {
    /// The points after position `pos` in direction `dir`, at most `max`, into `out`, up to
    /// the first that lies beyond `win` of azimuth or beyond [`STEP_REACH_M`] (or
    /// `reach_per_m` times its range) of the point at `pos`; returns how many.
    fn side(&self, pos: usize, dir: isize, max: usize, out: &mut Vec<usize>) -> usize {
        out.clear();
        let n = self.ring.len() as isize;
        let i0 = self.ring[pos] as usize;
        let o = &self.points[i0];
        // Squared, in f64 (where the squares of f32 differences are exact).
        let reach = f64::from(STEP_REACH_M).max(f64::from(self.part.range[i0]) * self.reach_per_m);
        let reach2 = reach * reach;
        for j in 1..=max as isize {
            let i = self.ring[(pos as isize + dir * j).rem_euclid(n) as usize] as usize;
            let q = &self.points[i];
            if i == i0 || ang(self.part.azimuth[i], self.part.azimuth[i0]) > self.win {
                break;
            }
            let (dx, dy) = (f64::from(q.x - o.x), f64::from(q.y - o.y));
            if dx * dx + dy * dy > reach2 {
                break;
            }
            out.push(i);
        }
        out.len()
    }
}

/// How far a ring step's sides reach per metre of range, beyond [`STEP_REACH_M`]: the radial
/// jump of the highest curb the selector takes (h_thr). A beam that meets the road at range r
/// lands h_thr·r/h nearer on such a curb's top (`h`: the mount height, metres), so the raised
/// side of a curb seen at a grazing angle lies that far from its road side. (This also spans
/// the returns of the sparsest sensor: h_thr/h is 0.13 at 1.8 m, its azimuth steps 0.006.)
fn ring_step_reach_per_m(p: &CandidateParams, mount_height_m: f64) -> f64 {
    if mount_height_m > 0.0 {
        p.max_height_m / mount_height_m
    } else {
        0.0
    }
}

/// Median and spread (largest minus smallest) of the heights of `idx`, metres.
fn median_spread(height: &[f32], idx: &[usize], buf: &mut Vec<f32>) -> (f64, f64) {
    buf.clear();
    buf.extend(idx.iter().map(|&i| height[i]));
    buf.sort_by(f32::total_cmp);
    let (lo, hi) = (buf[0], buf[buf.len() - 1]);
    (f64::from(buf[buf.len() / 2]), f64::from(hi - lo))
}

/// The ring steps of one ring (positions in `ring`): the raised side is the point at the
/// position and the `ring_step_points − 1` after it, the road side `ring_step_points` points the
/// other way after at most `ring_step_face_points` face points; of consecutive positions that pass, the
/// one with the largest step.
fn ring_steps(
    ring: &[u32],
    points: &[Point],
    part: &Partition,
    height: &[f32],
    p: &CandidateParams,
    win: f64,
    reach_per_m: f64,
) -> Vec<usize> {
    let k = p.ring_step_points.max(1);
    let n = ring.len();
    let mut found = Vec::new();
    if p.ring_step_m <= 0.0 || n < 2 * k + 1 {
        return found;
    }
    let view = RingView {
        ring,
        points,
        part,
        win,
        reach_per_m,
    };
    let (mut road, mut top, mut buf) = (Vec::new(), Vec::with_capacity(k), Vec::new());
    // Of the positions in a row that pass, the largest step, and of equal ones the fewest face
    // points skipped (the edge itself, not a point on the top before it).
    let better = |a: (f64, usize), b: (f64, usize)| a.0 > b.0 || (a.0 == b.0 && a.1 < b.1);
    let mut best: Option<(usize, (f64, usize))> = None;
    // Heights by ring position, for a quick necessary test before the windows are gathered (the
    // highest of the raised side less the lowest of any road side reaches the step), padded by
    // `reach` on each end with the other end's heights so the ring wraps without arithmetic.
    let reach = (k + p.ring_step_face_points).min(n);
    let hr: Vec<f32> = ring[n - reach..]
        .iter()
        .chain(ring)
        .chain(&ring[..reach])
        .map(|&i| height[i as usize])
        .collect();
    // The highest of every k heights from position j on, the lowest of every `reach`.
    let top_max = window_extreme(&hr, k, f32::max);
    let low_min = window_extreme(&hr, reach, f32::min);
    let may_step = |top: f32, low: f32| f64::from(top) - f64::from(low) >= p.ring_step_m;
    for (pos, &i) in ring.iter().enumerate() {
        let i = i as usize;
        let mut step: Option<(f64, usize)> = None;
        // Road side before the point (dir −1, raised side from it on) or after it (dir 1).
        let c = pos + reach;
        let may = [
            may_step(top_max[c], low_min[c - reach]),
            may_step(top_max[c + 1 - k], low_min[c + 1]),
        ];
        if f64::from(height[i]) <= p.max_height_m && (may[0] || may[1]) {
            for (dir, _) in [(-1isize, may[0]), (1, may[1])].into_iter().filter(|d| d.1) {
                if view.side(pos, -dir, k - 1, &mut top) < k - 1 {
                    continue;
                }
                top.push(i);
                let (h_top, s_top) = median_spread(height, &top, &mut buf);
                // The road side after `skip` face points: `k` of the points gathered once.
                let m = view.side(pos, dir, p.ring_step_face_points + k, &mut road);
                for skip in (0..=p.ring_step_face_points).take_while(|&skip| skip + k <= m) {
                    let (h_road, s_road) = median_spread(height, &road[skip..skip + k], &mut buf);
                    let d = h_top - h_road;
                    if d >= p.ring_step_m
                        && h_road.abs() <= p.ring_step_road_tol_m
                        && s_top <= p.ring_step_flat_m
                        && s_road <= p.ring_step_flat_m
                    {
                        let c = (d, skip);
                        if step.is_none_or(|b| better(c, b)) {
                            step = Some(c);
                        }
                    }
                }
            }
        }
        match (step, best) {
            (Some(d), Some((_, b))) if better(d, b) => best = Some((pos, d)),
            (Some(d), None) => best = Some((pos, d)),
            (None, Some((b, _))) => {
                found.push(b);
                best = None;
            }
            _ => {}
        }
    }
    if let Some((b, _)) = best {
        found.push(b);
    }
    found
}

/// `f` (`f32::max` or `f32::min`) of every `w` consecutive values from each position on:
/// `v.len() − w + 1` values (none when `w` is 0 or longer than `v`). Each window is covered by
/// two overlapping windows of the largest power of two within it, built in `log₂ w` passes over
/// neighbouring pairs that run in vector lanes. `f32::max` and `f32::min` skip NaN, so a window
/// is the extreme of its numbers (NaN only when it holds nothing else).
fn window_extreme(v: &[f32], w: usize, f: impl Fn(f32, f32) -> f32 + Copy) -> Vec<f32> {
    if w == 0 || w > v.len() {
        return Vec::new();
    }
    let mut cur = v.to_vec();
    let mut span = 1;
    while 2 * span <= w {
        cur = cur
            .iter()
            .zip(&cur[span..])
            .map(|(&a, &b)| f(a, b))
            .collect();
        span *= 2;
    }
    let n = v.len() - w + 1;
    let (a, b) = (&cur[..n], &cur[w - span..][..n]);
    a.iter().zip(b).map(|(&x, &y)| f(x, y)).collect()
}

/// Select curb points from a labelled scan (`height` above road and `obstacle` flag per point)
/// of a sensor `mount_height_m` above the road.
pub fn select(
    points: &[Point],
    part: &Partition,
    grid: &PolarGrid,
    height: &[f32],
    obstacle: &[bool],
    p: &CandidateParams,
    mount_height_m: f64,
) -> Vec<CurbPoint> {
    let free = free_range(grid, part, height, obstacle, p);
    let reach_per_m = ring_step_reach_per_m(p, mount_height_m);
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
    let win = p.road_window_deg.to_radians();
    let mut out = Vec::new();
    let mut keyed: Vec<u64> = Vec::new();
    let mut gaps: Vec<f64> = Vec::new();
    for ring in &mut rings {
        // By azimuth, ties in the file's order: one integer key per point, the azimuth's
        // total order above its index (the ring lists its points by index). A ring in scan
        // order is a few sorted runs, which the stable sort merges in linear time.
        keyed.clear();
        keyed
            .extend(ring.iter().map(|&i| {
                (u64::from(ordered_bits(part.azimuth[i as usize])) << 32) | u64::from(i)
            }));
        keyed.sort();
        ring.clear();
        ring.extend(keyed.iter().map(|&k| k as u32));
        let mut picked = label_boundaries(ring, points, part, height, obstacle, p, &mut gaps);
        let labelled = picked.len();
        for pos in ring_steps(ring, points, part, height, p, win, reach_per_m) {
            if !picked[..labelled].contains(&pos) {
                picked.push(pos);
            }
        }
        for pos in picked {
            let i = ring[pos] as usize;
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
    out
}

/// The bits of `v` as an unsigned integer in [`f32::total_cmp`]'s order.
fn ordered_bits(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

/// The label test on one ring (`ring`: indices into the scan, by azimuth): positions of the
/// boundary points of obstacle clusters that stand within h_thr above the road with enough
/// road points beside them, before the distance and tall filters. `gaps` is scratch.
fn label_boundaries(
    ring: &[u32],
    points: &[Point],
    part: &Partition,
    height: &[f32],
    obstacle: &[bool],
    p: &CandidateParams,
    gaps: &mut Vec<f64>,
) -> Vec<usize> {
    let gap = p.cluster_gap_deg.to_radians();
    let win = p.road_window_deg.to_radians();
    let n = ring.len();
    let mut picked = Vec::new();
    let obs: Vec<usize> = (0..n).filter(|&k| obstacle[ring[k] as usize]).collect();
    if obs.is_empty() || obs.len() == n {
        return picked;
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
            let h = height[ring[pos] as usize] as f64;
            if h <= p.max_height_m && road_beside(pos, dir) {
                picked.push(pos);
            }
        }
    }
    picked
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One ring of `n` returns 5 m around the sensor (x forward, y left), at heights `z(az)`.
    fn ring_of(n: usize, z: impl Fn(f64) -> f64) -> Vec<Point> {
        (0..n)
            .map(|k| {
                let az =
                    -std::f64::consts::PI + (k as f64 + 0.5) * std::f64::consts::TAU / n as f64;
                Point {
                    x: (5.0 * az.cos()) as f32,
                    y: (5.0 * az.sin()) as f32,
                    z: z(az) as f32,
                    intensity: 0.0,
                    ring: 0,
                }
            })
            .collect()
    }

    /// The test rings' sensor height above their road, metres.
    const MOUNT_M: f64 = 1.73;

    fn reach(p: &CandidateParams) -> f64 {
        ring_step_reach_per_m(p, MOUNT_M)
    }

    /// The ring steps of one ring (the points in order, the road model at `model`) whose
    /// sides reach `reach_per_m` per metre of range beyond 0.8 m, as point indices.
    fn steps_reaching(
        points: &[Point],
        model: f32,
        p: &CandidateParams,
        reach_per_m: f64,
    ) -> Vec<usize> {
        let part = Partition::new(&PolarGrid::default(), points);
        let height: Vec<f32> = points.iter().map(|q| q.z - model).collect();
        let ring: Vec<u32> = (0..points.len() as u32).collect();
        let win = p.road_window_deg.to_radians();
        ring_steps(&ring, points, &part, &height, p, win, reach_per_m)
    }

    fn steps_of(points: &[Point], model: f32, p: &CandidateParams) -> (Vec<usize>, Vec<CurbPoint>) {
        let grid = PolarGrid::default();
        let part = Partition::new(&grid, points);
        let height: Vec<f32> = points.iter().map(|q| q.z - model).collect();
        let obstacle: Vec<bool> = height.iter().map(|&h| h > 0.035).collect();
        // The ring is the points in order: positions are point indices.
        let steps = steps_reaching(points, model, p, reach(p));
        (
            steps,
            select(points, &part, &grid, &height, &obstacle, p, MOUNT_M),
        )
    }

    #[test]
    fn a_ring_step_is_found_where_the_road_model_is_too_high_for_the_labels() {
        // A 10 cm sidewalk on the left half (azimuth 0..π), the road model 8 cm too high: the
        // sidewalk is 2 cm above the model, no obstacle, so the label test finds nothing.
        let n = 2000;
        let pts = ring_of(n, |az| if az >= 0.0 { -1.63 } else { -1.73 });
        let p = CandidateParams::default();
        let (steps, curbs) = steps_of(&pts, -1.65, &p);
        // Both edges of the sidewalk, each at its first raised point.
        let at_edge = |i: usize| {
            (pts[i].z + 1.63).abs() < 1e-6 && {
                let (a, b) = (pts[(i + n - 1) % n].z, pts[(i + 1) % n].z);
                a.min(b) < -1.7
            }
        };
        assert!(
            !steps.is_empty() && steps.iter().all(|&i| at_edge(i)),
            "{steps:?}"
        );
        assert!(
            steps.contains(&(n / 2)) && steps.contains(&(n - 1)),
            "{steps:?}"
        );
        assert_eq!(curbs.len(), steps.len(), "{curbs:?}");
        // Off, nothing is found.
        let off = CandidateParams {
            ring_step_m: 0.0,
            ..p
        };
        let (steps, curbs) = steps_of(&pts, -1.65, &off);
        assert!(steps.is_empty() && curbs.is_empty(), "{steps:?} {curbs:?}");
    }

    #[test]
    fn window_extremes_are_those_of_every_window() {
        let v: Vec<f32> = (0..37u32)
            .map(|i| ((i * 7919) % 23) as f32 - 11.0)
            .collect();
        for w in 0..=v.len() + 1 {
            let fold = |init: f32, f: fn(f32, f32) -> f32| -> Vec<f32> {
                if w == 0 || w > v.len() {
                    return Vec::new();
                }
                v.windows(w)
                    .map(|s| s.iter().fold(init, |a, &b| f(a, b)))
                    .collect()
            };
            assert_eq!(
                window_extreme(&v, w, f32::max),
                fold(f32::MIN, f32::max),
                "max, {w}"
            );
            assert_eq!(
                window_extreme(&v, w, f32::min),
                fold(f32::MAX, f32::min),
                "min, {w}"
            );
        }
    }

    #[test]
    fn the_tall_filter_reaches_its_radius_wherever_the_point_lies_in_its_cell() {
        let p = CandidateParams::default();
        let at = |x: f32, y: f32, z: f32| Point {
            x,
            y,
            z,
            intensity: 0.0,
            ring: 0,
        };
        // A boundary at (x0, y0) and a point 1.5 m up at `d` beside it, for positions of the
        // pair across a cell (the cells are `tall_radius_m` wide).
        for k in 0..8 {
            let (x0, y0) = (6.0 + 0.1 * k as f32, -3.0 + 0.07 * k as f32);
            for (d, near) in [(0.0, true), (0.7, true), (0.8, false), (1.2, false)] {
                for (dx, dy) in [(d, 0.0), (0.0, -d), (-0.6 * d, 0.8 * d)] {
                    let pts = [at(x0 + dx, y0 + dy, -0.2), at(x0 + 3.0, y0, -1.7)];
                    let height = [1.5, 0.0];
                    let map = TallMap::new(&pts, &height, &p);
                    assert_eq!(
                        map.near(x0, y0),
                        near,
                        "{d} m off ({dx}, {dy}) at {x0}, {y0}"
                    );
                    // Below the height, or with the filter off, nothing is tall.
                    let low = TallMap::new(&pts, &[1.1, 0.0], &p);
                    let off = CandidateParams {
                        tall_height_m: 0.0,
                        ..p
                    };
                    assert!(!low.near(x0, y0) && !TallMap::new(&pts, &height, &off).near(x0, y0));
                }
            }
        }
    }

    #[test]
    fn ordered_bits_sort_as_total_cmp() {
        let mut v = vec![
            0.0f32,
            -0.0,
            1.0,
            -1.0,
            f32::MIN,
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
            3.1,
            -3.1,
        ];
        v.extend((0..500).map(|k| (k as f32 * 0.7).sin() * 3.2));
        for a in &v {
            for b in &v {
                assert_eq!(
                    ordered_bits(*a).cmp(&ordered_bits(*b)),
                    a.total_cmp(b),
                    "{a} {b}"
                );
            }
        }
    }

    #[test]
    fn a_curb_seen_at_a_grazing_angle_is_found_across_its_radial_jump() {
        // A ring meeting the road at 20 m from 1.73 m up: on the 12 cm sidewalk of the left
        // half it lands 0.12 · 20 / 1.73 = 1.39 m nearer, so across the edge the ring jumps
        // farther than 0.8 m. The reach for the highest curb the selector takes (h_thr = 24 cm,
        // 2.8 m at 20 m) spans it.
        let n = 2000;
        let pts: Vec<Point> = (0..n)
            .map(|k| {
                let az =
                    -std::f64::consts::PI + (k as f64 + 0.5) * std::f64::consts::TAU / n as f64;
                let (r, z) = if az >= 0.0 {
                    (20.0 - 0.12 * 20.0 / MOUNT_M, -MOUNT_M + 0.12)
                } else {
                    (20.0, -MOUNT_M)
                };
                Point {
                    x: (r * az.cos()) as f32,
                    y: (r * az.sin()) as f32,
                    z: z as f32,
                    intensity: 0.0,
                    ring: 0,
                }
            })
            .collect();
        let p = CandidateParams::default();
        assert!((reach(&p) * 20.0 - 0.24 * 20.0 / MOUNT_M).abs() < 1e-12);
        let (steps, _) = steps_of(&pts, -MOUNT_M as f32, &p);
        assert!(steps.contains(&(n / 2)), "{steps:?}");
        // Within 0.8 m alone, no road side fits beside the edge.
        let near = steps_reaching(&pts, -MOUNT_M as f32, &p, 0.0);
        assert!(!near.contains(&(n / 2)), "{near:?}");
        assert_eq!(ring_step_reach_per_m(&p, 0.0), 0.0);
    }

    #[test]
    fn a_grazing_beams_returns_from_the_curb_face_are_skipped() {
        // A 24 cm curb on the left half whose face a grazing beam hits 6 times on the way up
        // (3.5, 7, …, 21 cm). With up to 2 face points skipped, no road side is both flat and
        // on the road; the default skips 4, and the step is found on the face's top return.
        let n = 2000;
        let face = [0.035, 0.07, 0.105, 0.14, 0.175, 0.21];
        let pts = ring_of(n, |az| {
            let k = ((az + std::f64::consts::PI) / std::f64::consts::TAU * n as f64) as usize;
            let h = match k.checked_sub(n / 2) {
                None => 0.0,
                Some(j) if j < face.len() => face[j],
                Some(_) => 0.24,
            };
            -1.73 + h
        });
        let p = CandidateParams::default();
        assert_eq!(p.ring_step_face_points, 4);
        let (steps, _) = steps_of(&pts, -1.73, &p);
        assert!(steps.contains(&(n / 2 + 5)), "{steps:?}");
        let two = CandidateParams {
            ring_step_face_points: 2,
            ..p
        };
        let (steps, _) = steps_of(&pts, -1.73, &two);
        assert!(
            !steps.iter().any(|&i| (n / 2..n / 2 + 8).contains(&i)),
            "{steps:?}"
        );
    }

    #[test]
    fn a_surface_drifting_across_the_obstacle_threshold_is_no_ring_step() {
        // The ground rises 8 cm over a quarter turn (7.9 m of ring) and falls back over the
        // next: the labels turn obstacle half way up and their test reports that boundary; the
        // ring-step test does not.
        let n = 2000;
        let quarter = std::f64::consts::FRAC_PI_2;
        let pts = ring_of(n, |az| {
            -1.75 + 0.08 * (1.0 - (az.clamp(0.0, 2.0 * quarter) - quarter).abs() / quarter)
        });
        let p = CandidateParams::default();
        let (steps, curbs) = steps_of(&pts, -1.75, &p);
        assert!(steps.is_empty(), "{steps:?}");
        assert!(
            !curbs.is_empty(),
            "the label test reports the threshold crossing"
        );
    }

    #[test]
    fn a_slope_or_a_wall_beside_the_road_is_no_ring_step() {
        // From the road straight up a wall (1 cm a point) and a 30 cm-high kerb-less bank: the
        // raised side is not flat, or too high.
        let n = 2000;
        for top in [0.3, 2.0] {
            let pts = ring_of(n, |az| {
                if az < 0.0 {
                    -1.73
                } else {
                    -1.73 + (az * 1000.0 * 0.01).min(top)
                }
            });
            let (steps, _) = steps_of(&pts, -1.73, &CandidateParams::default());
            assert!(
                steps.iter().all(|&i| f64::from(pts[i].z + 1.73) <= 0.24),
                "top {top}: {steps:?}"
            );
        }
    }
}
