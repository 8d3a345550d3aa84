//! Ring recovery: from the file order of scans stored one laser after another
//! ([`rings_from_order`], KITTI), or from the elevation angle with a laser table
//! ([`LaserTable`], HDL-64E by default).
use std::path::Path;

use super::Point;
use crate::error::{Error, Result};
use crate::polar::atan2;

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

/// Elevation of a point above the sensor's horizontal plane, degrees.
pub fn elevation_deg(p: &Point) -> f32 {
    atan2(p.z, (p.x * p.x + p.y * p.y).sqrt()).to_degrees()
}

/// Recover rings from the file order of a scan stored one laser after another, each laser one
/// azimuth turn (KITTI's velodyne files): walking the points, a laser ends after about one turn
/// of azimuth, at the sharpest elevation step within ±20° of that turn (a quarter turn or more
/// before the end of the file). The lasers found are
/// numbered by their median elevation, 0 = lowest, and the count is returned. `None` (points
/// unchanged) when the order is not of that kind: fewer than 8 or more than 200 turns, or too
/// few points.
pub fn rings_from_order(points: &mut [Point]) -> Option<usize> {
    use std::f32::consts::{PI, TAU};
    let n = points.len();
    if n < 2000 {
        return None;
    }
    // Cumulative forward azimuth; a step back (noise, or the next laser starting a little
    // behind the end of the last) counts as no rotation.
    let mut cum = Vec::with_capacity(n);
    let mut prev = atan2(points[0].y, points[0].x);
    let mut u = 0f64;
    for p in points.iter() {
        let a = atan2(p.y, p.x);
        let d = (a - prev).rem_euclid(TAU);
        if d < PI {
            u += d as f64;
        }
        prev = a;
        cum.push(u);
    }
    let turns = u / std::f64::consts::TAU;
    if !(7.0..=200.0).contains(&turns) {
        return None;
    }
    let el: Vec<f32> = points.iter().map(elevation_deg).collect();
    const WIN: f64 = 0.35; // rad, ±20°
    const K: usize = 4; // points averaged on each side of a candidate step
    let full = std::f64::consts::TAU;
    let mut starts = vec![0usize];
    let mut s = 0usize;
    loop {
        let lo = cum.partition_point(|&c| c - cum[s] < full - WIN);
        if lo >= n {
            break;
        }
        let hi = cum.partition_point(|&c| c - cum[s] <= full + WIN).min(n);
        // The step of the mean elevation of K points before and after each candidate.
        let mut best = (f32::NEG_INFINITY, lo.max(s + 1));
        for b in lo.max(s + K).max(K)..hi.min(n - K) {
            let before: f32 = el[b - K..b].iter().sum::<f32>() / K as f32;
            let after: f32 = el[b..b + K].iter().sum::<f32>() / K as f32;
            let step = (before - after).abs();
            if step > best.0 {
                best = (step, b);
            }
        }
        let b = best.1;
        // The last laser ends the file: a "step" with less than a quarter turn after it is
        // inside that laser.
        if b <= s || cum[n - 1] - cum[b] < full / 4.0 {
            break;
        }
        starts.push(b);
        s = b;
    }
    let g = starts.len();
    if !(8..=200).contains(&g) {
        return None;
    }
    starts.push(n);
    let mut median: Vec<(f32, usize)> = (0..g)
        .map(|k| {
            let mut e: Vec<f32> = el[starts[k]..starts[k + 1]].to_vec();
            e.sort_by(f32::total_cmp);
            (e[e.len() / 2], k)
        })
        .collect();
    median.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut rank = vec![0u16; g];
    for (r, &(_, k)) in median.iter().enumerate() {
        rank[k] = r as u16;
    }
    for k in 0..g {
        for p in &mut points[starts[k]..starts[k + 1]] {
            p.ring = rank[k];
        }
    }
    Some(g)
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

    /// A hand-made scan stored laser after laser (top laser first), each laser one turn that
    /// starts a few degrees after the last one ended, with gaps.
    fn laser_after_laser(lasers: usize, per_turn: usize) -> (Vec<Point>, Vec<u16>) {
        let t = LaserTable::uniform(lasers, -24.0, 2.0);
        let (mut pts, mut truth) = (Vec::new(), Vec::new());
        let mut a0 = 0.3f64;
        for ring in (0..lasers).rev() {
            let el = t.elevation_deg[ring].to_radians();
            for k in 0..per_turn {
                // A gap of a tenth of the turn in every third laser (sky, dark surfaces).
                if ring % 3 == 0 && (k * 10 / per_turn) == 4 {
                    continue;
                }
                let az = a0 + std::f64::consts::TAU * k as f64 / per_turn as f64;
                let r = 15.0 + 3.0 * (az * 3.0).sin();
                pts.push(Point {
                    x: (r * el.cos() * az.cos()) as f32,
                    y: (r * el.cos() * az.sin()) as f32,
                    z: (r * el.sin()) as f32,
                    intensity: 0.0,
                    ring: NO_RING,
                });
                truth.push(ring as u16);
            }
            a0 -= 0.05;
        }
        (pts, truth)
    }

    #[test]
    fn rings_recovered_from_file_order() {
        let (mut pts, truth) = laser_after_laser(32, 1000);
        assert_eq!(rings_from_order(&mut pts), Some(32));
        let wrong = pts
            .iter()
            .zip(&truth)
            .filter(|(p, t)| p.ring != **t)
            .count();
        assert!(wrong <= 32, "{wrong} points on the wrong ring");
    }

    #[test]
    fn file_order_of_another_kind_is_refused() {
        // Column after column (all lasers at one azimuth, then the next): one turn in all.
        let t = LaserTable::uniform(16, -15.0, 15.0);
        let mut cols: Vec<Point> = (0..500)
            .flat_map(|k| {
                let az = std::f64::consts::TAU * k as f64 / 500.0;
                t.elevation_deg.iter().map(move |e| {
                    let el = e.to_radians();
                    Point {
                        x: (10.0 * el.cos() * az.cos()) as f32,
                        y: (10.0 * el.cos() * az.sin()) as f32,
                        z: (10.0 * el.sin()) as f32,
                        intensity: 0.0,
                        ring: NO_RING,
                    }
                })
            })
            .collect();
        assert_eq!(rings_from_order(&mut cols), None);
        assert!(cols.iter().all(|p| p.ring == NO_RING));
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
