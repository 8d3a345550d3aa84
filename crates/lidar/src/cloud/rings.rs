//! Ring recovery: the laser elevation table (HDL-64E by default) and the ring of a point from its
//! elevation angle.
use std::path::Path;

use super::Point;
use crate::error::{Error, Result};

/// Elevation angles of the lasers (degrees above horizontal), used to recover ring indices.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserTable {
    /// Elevation per ring, degrees, ascending (ring 0 = lowest beam).
    pub elevation_deg: Vec<f64>,
}

impl LaserTable {
    /// Velodyne HDL-64E: upper block +2.0° … −8.33° (32 lasers), lower block −8.83° … −24.33°
    /// (32 lasers), equally spaced within a block (the nominal data-sheet layout).
    pub fn hdl64e() -> Self {
        let mut e: Vec<f64> = (0..32)
            .map(|i| 2.0 - i as f64 * (10.33 / 31.0))
            .chain((0..32).map(|i| -8.83 - i as f64 * (15.5 / 31.0)))
            .collect();
        e.sort_by(f64::total_cmp);
        LaserTable { elevation_deg: e }
    }

    /// A table with `n` lasers equally spaced from `lo_deg` to `hi_deg` (for small test sensors).
    pub fn uniform(n: usize, lo_deg: f64, hi_deg: f64) -> Self {
        let n = n.max(1);
        let step = if n > 1 {
            (hi_deg - lo_deg) / (n - 1) as f64
        } else {
            0.0
        };
        LaserTable {
            elevation_deg: (0..n).map(|i| lo_deg + step * i as f64).collect(),
        }
    }

    /// Parse a table from text: one elevation in degrees per line or comma-separated.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let mut e = Vec::new();
        for (i, line) in text.lines().enumerate() {
            for tok in line
                .split([',', ' ', '\t'])
                .filter(|t| !t.trim().is_empty())
            {
                let v: f64 = tok.trim().parse().map_err(|_| Error::Parse {
                    path: path.to_path_buf(),
                    line: i + 1,
                    field: "elevation_deg".into(),
                    value: tok.to_string(),
                })?;
                e.push(v);
            }
        }
        if e.is_empty() {
            return Err(Error::format(path, 0, "laser table has no angles"));
        }
        e.sort_by(f64::total_cmp);
        Ok(LaserTable { elevation_deg: e })
    }

    /// Number of lasers.
    pub fn len(&self) -> usize {
        self.elevation_deg.len()
    }

    /// True when the table is empty.
    pub fn is_empty(&self) -> bool {
        self.elevation_deg.is_empty()
    }

    /// Ring of the laser whose elevation is nearest to the point's elevation angle.
    pub fn ring_of(&self, p: &Point) -> u16 {
        let r = ((p.x as f64).powi(2) + (p.y as f64).powi(2)).sqrt();
        let el = (p.z as f64).atan2(r).to_degrees();
        let e = &self.elevation_deg;
        let i = e.partition_point(|&v| v < el);
        let best = if i == 0 {
            0
        } else if i >= e.len() {
            e.len() - 1
        } else if (e[i] - el).abs() < (el - e[i - 1]).abs() {
            i
        } else {
            i - 1
        };
        best as u16
    }

    /// Fill every point's ring from its elevation angle (overwrites existing rings).
    pub fn assign_rings(&self, points: &mut [Point]) {
        for p in points {
            p.ring = self.ring_of(p);
        }
    }
}

impl Default for LaserTable {
    fn default() -> Self {
        Self::hdl64e()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::NO_RING;

    #[test]
    fn hdl64e_table_spans_the_datasheet_range() {
        let t = LaserTable::hdl64e();
        assert_eq!(t.len(), 64);
        assert!((t.elevation_deg[0] + 24.33).abs() < 1e-9);
        assert!((t.elevation_deg[63] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn ring_recovered_from_elevation() {
        let t = LaserTable::hdl64e();
        for (ring, &e) in t.elevation_deg.iter().enumerate() {
            let el = e.to_radians();
            let p = Point {
                x: (20.0 * el.cos()) as f32,
                y: 0.0,
                z: (20.0 * el.sin()) as f32,
                intensity: 0.0,
                ring: NO_RING,
            };
            assert_eq!(t.ring_of(&p) as usize, ring);
        }
    }
}
