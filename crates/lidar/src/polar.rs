//! Polar partition (§3.1.2): a radius array × an azimuth array gives fan-shaped sectors; sectors
//! with the same azimuth index form a segment. Each point gets its range, azimuth and sector.
use crate::cloud::Point;

/// `v.floor() as i32` without a call to libm's `floorf` (which a build for the baseline x86-64,
/// without SSE4.1's `roundss`, makes for every cell index): the same value for every `v`,
/// saturating beyond the `i32` range and 0 for NaN.
pub fn floor_i32(v: f32) -> i32 {
    let t = v as i32;
    if (t as f32) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// The angle of the direction (`x`, `y`), radians in −π..π (a point's azimuth from its `y`
/// and `x`, its elevation from its `z` and range): the correctly rounded angle within one unit
/// in the last place, nearly always exactly (as libm's `y.atan2(x)`), at a fraction of its
/// cost. The argument is reduced to |t| ≤ tan(π/8) and atan(t)/t is a degree-7 polynomial in
/// t² (relative error below 1e-12), all in f64.
pub fn atan2(y: f32, x: f32) -> f32 {
    if is_regular(y, x) {
        atan2_regular(y, x)
    } else {
        // Zeros, infinities and NaN: libm's conventions.
        y.atan2(x)
    }
}

/// Whether [`atan2_regular`] serves (`y`, `x`): the larger magnitude is finite and not zero.
#[inline(always)]
fn is_regular(y: f32, x: f32) -> bool {
    let (ax, ay) = (f64::from(x).abs(), f64::from(y).abs());
    let den = if ay > ax { ay } else { ax };
    den > 0.0 && den.is_finite()
}

/// [`atan2`] where [`is_regular`] holds, written without branches (selects only), so that a
/// loop over many points runs it in vector lanes: every operation is the same IEEE operation
/// as in one lane, so the values are the same bit for bit.
#[inline(always)]
fn atan2_regular(y: f32, x: f32) -> f32 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    const TAN_PI_8: f64 = 0.414_213_562_373_095_1;
    const C: [f64; 8] = [
        0.999_999_999_999_706_9,
        -0.333_333_332_929_914_6,
        0.199_999_942_971_337_55,
        -0.142_854_255_687_984_35,
        0.111_040_607_230_690_55,
        -0.089_974_458_438_600_91,
        0.069_941_048_450_920_3,
        -0.037_975_987_314_888_715,
    ];
    let (yd, xd) = (f64::from(y), f64::from(x));
    let (ax, ay) = (xd.abs(), yd.abs());
    let steep = ay > ax;
    let (num, den) = if steep { (ax, ay) } else { (ay, ax) };
    let t = num / den;
    let big = t > TAN_PI_8;
    let reduced = (t - 1.0) / (t + 1.0);
    let u = if big { reduced } else { t };
    let base = if big { FRAC_PI_4 } else { 0.0 };
    let s = u * u;
    let mut poly = C[7];
    for &c in C[..7].iter().rev() {
        poly = poly * s + c;
    }
    let mut a = base + u * poly;
    a = if steep { FRAC_PI_2 - a } else { a };
    a = if xd < 0.0 { PI - a } else { a };
    a = if y.is_sign_negative() { -a } else { a };
    a as f32
}

/// Horizontal range (metres) and azimuth ([`atan2`], radians) of every point: one pass
/// without branches that the compiler runs in vector lanes (built for this machine's vector
/// units, chosen at run time), then [`atan2`]'s special cases mended.
fn range_azimuth(points: &[Point]) -> (Vec<f32>, Vec<f32>) {
    let (mut range, mut azimuth) = (vec![0.0; points.len()], vec![0.0; points.len()]);
    range_azimuth_lanes(points, &mut range, &mut azimuth);
    for (q, a) in points.iter().zip(azimuth.iter_mut()) {
        if !is_regular(q.y, q.x) {
            *a = q.y.atan2(q.x);
        }
    }
    (range, azimuth)
}

/// The branch-free pass of [`range_azimuth`].
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2", "aarch64+neon"))]
fn range_azimuth_lanes(points: &[Point], range: &mut [f32], azimuth: &mut [f32]) {
    for ((q, r), a) in points.iter().zip(range.iter_mut()).zip(azimuth.iter_mut()) {
        *r = (q.x * q.x + q.y * q.y).sqrt();
        *a = atan2_regular(q.y, q.x);
    }
}

/// Sector id for points outside the grid.
pub const OUTSIDE: u32 = u32::MAX;

/// The partition layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolarGrid {
    /// Radius edges, metres, ascending (sector n spans `radii[n]..radii[n+1]`).
    pub radii_m: Vec<f64>,
    /// Number of equal azimuth bins over 360°.
    pub azimuth_bins: usize,
}

impl Default for PolarGrid {
    /// 0.5 m rings from 2 m to 20 m, 1 m to 40 m, 2 m to 80 m; 2° segments.
    fn default() -> Self {
        let mut r: Vec<f64> = (0..36).map(|i| 2.0 + 0.5 * i as f64).collect();
        r.extend((0..20).map(|i| 20.0 + i as f64));
        r.extend((0..=20).map(|i| 40.0 + 2.0 * i as f64));
        PolarGrid {
            radii_m: r,
            azimuth_bins: 180,
        }
    }
}

impl PolarGrid {
    /// Number of radial sectors per segment.
    pub fn n_radial(&self) -> usize {
        self.radii_m.len().saturating_sub(1)
    }

    /// Total sectors.
    pub fn n_sectors(&self) -> usize {
        self.n_radial() * self.azimuth_bins
    }

    /// Centre radius of radial sector `n`, metres.
    pub fn centre(&self, n: usize) -> f64 {
        0.5 * (self.radii_m[n] + self.radii_m[n + 1])
    }

    /// Segment index of an azimuth in radians (−π..π).
    pub fn segment_of(&self, az: f32) -> usize {
        let t = (az as f64 + std::f64::consts::PI) / std::f64::consts::TAU;
        ((t * self.azimuth_bins as f64) as usize).min(self.azimuth_bins - 1)
    }

    /// Radial index of a range, or `None` outside the radius array (or NaN).
    pub fn radial_of(&self, r: f32) -> Option<usize> {
        let r = r as f64;
        let e = &self.radii_m;
        if e.len() < 2 || !(r >= e[0] && r < e[e.len() - 1]) {
            return None;
        }
        Some(e.partition_point(|&v| v <= r) - 1)
    }
}

/// [`PolarGrid::radial_of`] for many ranges: a table over equal range cells, each naming the
/// radial bin at its start, corrected by comparing with the edges (the same bins, no search).
struct RadialIndex<'a> {
    edges: &'a [f64],
    first: f64,
    inv_cell: f64,
    start: Vec<u32>,
}

impl<'a> RadialIndex<'a> {
    /// At most this many cells (a grid with very close edges walks a few edges per lookup).
    const MAX_CELLS: usize = 4096;

    fn new(grid: &'a PolarGrid) -> Self {
        let e = &grid.radii_m[..];
        if e.len() < 2 {
            return RadialIndex {
                edges: e,
                first: f64::INFINITY,
                inv_cell: 0.0,
                start: Vec::new(),
            };
        }
        let (first, last) = (e[0], e[e.len() - 1]);
        let min_gap = e
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min);
        let cells = ((last - first) / min_gap)
            .ceil()
            .clamp(1.0, Self::MAX_CELLS as f64) as usize;
        let cell = (last - first) / cells as f64;
        let start = (0..cells)
            .map(|c| {
                let r = first + c as f64 * cell;
                (e.partition_point(|&v| v <= r).max(1) - 1) as u32
            })
            .collect();
        RadialIndex {
            edges: e,
            first,
            inv_cell: 1.0 / cell,
            start,
        }
    }

    /// The radial bin `k` with `edges[k] ≤ r < edges[k + 1]`, `None` outside the grid.
    fn of(&self, r: f32) -> Option<usize> {
        let r = f64::from(r);
        let e = self.edges;
        if self.start.is_empty() || !(r >= self.first && r < e[e.len() - 1]) {
            return None;
        }
        let c = (((r - self.first) * self.inv_cell) as usize).min(self.start.len() - 1);
        let mut k = self.start[c] as usize;
        while k > 0 && e[k] > r {
            k -= 1;
        }
        while e[k + 1] <= r {
            k += 1;
        }
        Some(k)
    }
}

/// A partitioned scan: per point range, azimuth and sector; per sector its lowest point.
#[derive(Debug, Clone)]
pub struct Partition {
    /// Horizontal range per point, metres.
    pub range: Vec<f32>,
    /// Azimuth per point, radians (−π..π, 0 = forward, positive = left).
    pub azimuth: Vec<f32>,
    /// Sector id per point (`segment * n_radial + radial`), or [`OUTSIDE`].
    pub sector: Vec<u32>,
    /// Index of the lowest point per sector, or [`OUTSIDE`] for empty sectors.
    pub lowest: Vec<u32>,
}

/// Points lower than this are spurious (returns below the ground, as KITTI has at −20 to
/// −30 m) and stay out of the partition: `z < base_m − per_m · range`, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Floor {
    /// Height at the sensor, metres (sensor frame; negative).
    pub base_m: f32,
    /// Drop per metre of range.
    pub per_m: f32,
}

impl Partition {
    /// Partition `points` on `grid`.
    pub fn new(grid: &PolarGrid, points: &[Point]) -> Self {
        Self::with_floor(grid, points, None)
    }

    /// Partition `points` on `grid`, leaving points below `floor` outside.
    pub fn with_floor(grid: &PolarGrid, points: &[Point], floor: Option<Floor>) -> Self {
        let n = points.len();
        let nr = grid.n_radial();
        let radial = RadialIndex::new(grid);
        let (range, azimuth) = range_azimuth(points);
        let mut p = Partition {
            range,
            azimuth,
            sector: Vec::with_capacity(n),
            lowest: vec![OUTSIDE; grid.n_sectors()],
        };
        // The height of each sector's lowest point so far, beside its index (no read back
        // into the scan per point).
        let mut low_z = vec![f32::INFINITY; grid.n_sectors()];
        for (i, pt) in points.iter().enumerate() {
            let (r, az) = (p.range[i], p.azimuth[i]);
            let below = floor.is_some_and(|f| pt.z < f.base_m - f.per_m * r);
            let s = match radial.of(r) {
                Some(k) if !below => (grid.segment_of(az) * nr + k) as u32,
                _ => OUTSIDE,
            };
            p.sector.push(s);
            if s != OUTSIDE {
                let s = s as usize;
                // The first point of a sector, or one strictly lower (a NaN height never
                // replaces, and a sector of NaN heights keeps its first point).
                if p.lowest[s] == OUTSIDE || low_z[s] > pt.z {
                    p.lowest[s] = i as u32;
                    low_z[s] = pt.z;
                }
            }
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i32_is_floor_as_i32() {
        let mut cases = vec![
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            2.999_999_8,
            -2.999_999_8,
            8_388_607.5,
            -8_388_608.0,
            3e9,
            -3e9,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
        ];
        cases.extend((-4000..4000).map(|k| k as f32 * 0.037));
        for v in cases {
            assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
        }
    }

    #[test]
    fn sectors_follow_equations_13_and_14() {
        let g = PolarGrid {
            radii_m: vec![1.0, 2.0, 4.0],
            azimuth_bins: 4,
        };
        let pts = [
            Point {
                x: 1.5,
                y: 0.1,
                z: 0.0,
                intensity: 0.0,
                ring: 0,
            },
            Point {
                x: 1.5,
                y: 0.1,
                z: -1.0,
                intensity: 0.0,
                ring: 0,
            },
            Point {
                x: -3.0,
                y: -0.1,
                z: 0.0,
                intensity: 0.0,
                ring: 0,
            },
            Point {
                x: 5.0,
                y: 0.0,
                z: 0.0,
                intensity: 0.0,
                ring: 0,
            },
        ];
        let p = Partition::new(&g, &pts);
        // azimuth ≈ 0 → bin 2 (of −π..π in 4 bins); range 1.5 → radial 0.
        assert_eq!(p.sector[0], 2 * 2);
        assert_eq!(p.lowest[4], 1);
        // azimuth ≈ −π → bin 0; range 3 → radial 1.
        assert_eq!(p.sector[2], 1);
        assert_eq!(p.sector[3], OUTSIDE);
    }

    #[test]
    fn atan2_is_the_rounded_angle_within_one_ulp_and_nearly_always_exact() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut cases: Vec<(f32, f32)> = (0..400_000)
            .map(|i| {
                let scale = [1e-3, 1.0, 30.0, 1e4][i % 4];
                (
                    ((next() - 0.5) * scale) as f32,
                    ((next() - 0.5) * scale) as f32,
                )
            })
            .collect();
        // The axes, the diagonals, tan(π/8) and the signed zeros.
        for v in [0.0f32, -0.0, 1.0, -1.0, 0.414_213_57, -0.414_213_57, 3.5] {
            for w in [0.0f32, -0.0, 1.0, -1.0, 2.414_213_6, -2.414_213_6, 3.5] {
                cases.push((v, w));
            }
        }
        let mut exact = 0;
        for &(y, x) in &cases {
            let want = (f64::from(y)).atan2(f64::from(x)) as f32;
            let got = atan2(y, x);
            if got == want {
                exact += 1;
            } else {
                assert!(
                    got == want.next_up() || got == want.next_down(),
                    "atan2({y}, {x}): {got} against {want}"
                );
            }
            assert_eq!(got.is_sign_negative(), want.is_sign_negative(), "{y} {x}");
        }
        assert!(
            exact as f64 >= 0.999 * cases.len() as f64,
            "{exact} of {}",
            cases.len()
        );
        assert!(atan2(f32::NAN, 1.0).is_nan());
        assert_eq!(
            atan2(f32::INFINITY, f32::INFINITY),
            f32::INFINITY.atan2(f32::INFINITY)
        );
        // The many-point pass (vector lanes where the machine has them) gives the same ranges
        // and azimuths bit for bit, special cases included (a NaN as a NaN).
        cases.extend([
            (f32::NAN, 1.0),
            (1.0, f32::NAN),
            (f32::INFINITY, 2.0),
            (-3.0, f32::NEG_INFINITY),
            (f32::INFINITY, f32::INFINITY),
            (f32::MAX, f32::MAX),
        ]);
        let pts: Vec<Point> = cases
            .iter()
            .map(|&(y, x)| Point {
                x,
                y,
                z: 0.0,
                intensity: 0.0,
                ring: 0,
            })
            .collect();
        let (range, azimuth) = range_azimuth(&pts);
        assert_eq!((range.len(), azimuth.len()), (pts.len(), pts.len()));
        let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for (k, q) in pts.iter().enumerate() {
            let r = (q.x * q.x + q.y * q.y).sqrt();
            assert!(same(range[k], r), "range of ({}, {})", q.x, q.y);
            assert!(
                same(azimuth[k], atan2(q.y, q.x)),
                "azimuth of ({}, {})",
                q.x,
                q.y
            );
        }
    }

    #[test]
    fn the_radial_table_gives_the_bins_of_the_edge_search() {
        let odd = PolarGrid {
            radii_m: vec![0.0, 0.3, 0.31, 2.0, 2.0001, 7.5, 80.0],
            azimuth_bins: 8,
        };
        let dense = PolarGrid {
            radii_m: (0..10_000).map(|i| 1.0 + 0.001 * i as f64).collect(),
            azimuth_bins: 8,
        };
        for g in [PolarGrid::default(), odd, dense] {
            let idx = RadialIndex::new(&g);
            let mut rs: Vec<f32> = (0..200_000).map(|i| i as f32 * 0.000_45 - 1.0).collect();
            // Every edge, and the floats just beside it.
            for &e in &g.radii_m {
                let e = e as f32;
                rs.extend([e, e.next_down(), e.next_up()]);
            }
            rs.extend([f32::INFINITY, f32::NEG_INFINITY, -0.0]);
            for r in rs {
                assert_eq!(idx.of(r), g.radial_of(r), "r = {r}");
            }
            assert_eq!((idx.of(f32::NAN), g.radial_of(f32::NAN)), (None, None));
        }
    }
}
