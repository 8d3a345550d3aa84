//! Polar partition (§3.1.2): a radius array × an azimuth array gives fan-shaped sectors; sectors
//! with the same azimuth index form a segment. Each point gets its range, azimuth and sector.
use crate::cloud::Point;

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

    /// Radial index of a range, or `None` outside the radius array.
    pub fn radial_of(&self, r: f32) -> Option<usize> {
        let r = r as f64;
        let e = &self.radii_m;
        if e.len() < 2 || r < e[0] || r >= e[e.len() - 1] {
            return None;
        }
        Some(e.partition_point(|&v| v <= r) - 1)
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
        let mut p = Partition {
            range: Vec::with_capacity(n),
            azimuth: Vec::with_capacity(n),
            sector: Vec::with_capacity(n),
            lowest: vec![OUTSIDE; grid.n_sectors()],
        };
        for (i, pt) in points.iter().enumerate() {
            let r = (pt.x * pt.x + pt.y * pt.y).sqrt();
            let az = pt.y.atan2(pt.x);
            p.range.push(r);
            p.azimuth.push(az);
            let below = floor.is_some_and(|f| pt.z < f.base_m - f.per_m * r);
            let s = match grid.radial_of(r) {
                Some(k) if !below => (grid.segment_of(az) * nr + k) as u32,
                _ => OUTSIDE,
            };
            p.sector.push(s);
            if s != OUTSIDE {
                let l = &mut p.lowest[s as usize];
                if *l == OUTSIDE || points[*l as usize].z > pt.z {
                    *l = i as u32;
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
}
