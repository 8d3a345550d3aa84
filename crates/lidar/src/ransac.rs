//! Baseline road model: one plane z = a·x + b·y + c fitted by RANSAC (inlier tolerance 0.3 m, as
//! the paper's ZHANG comparison), refined by least squares on its inliers.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::cloud::Point;

/// RANSAC parameters.
///
/// | Name | Default | Purpose |
/// |---|---|---|
/// | `tolerance_m` | 0.3 | inlier distance to the plane |
/// | `iterations` | 100 | random triplets tried |
/// | `score_points` | 4000 | points (evenly strided) used to score a plane |
/// | `seed` | 0 | random seed |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RansacParams {
    /// Inlier tolerance, metres.
    pub tolerance_m: f64,
    /// Iterations.
    pub iterations: usize,
    /// Points used for scoring.
    pub score_points: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            tolerance_m: 0.3,
            iterations: 100,
            score_points: 4000,
            seed: 0,
        }
    }
}

/// A plane z = a·x + b·y + c (sensor frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// dz/dx.
    pub a: f64,
    /// dz/dy.
    pub b: f64,
    /// z at the origin, metres.
    pub c: f64,
}

impl Plane {
    /// Plane height at (x, y).
    pub fn z(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
}

fn lsq(points: &[Point], idx: impl Iterator<Item = usize>) -> Option<Plane> {
    // Normal equations for z = a x + b y + c.
    let mut m = [[0f64; 3]; 3];
    let mut v = [0f64; 3];
    for i in idx {
        let p = &points[i];
        let r = [p.x as f64, p.y as f64, 1.0];
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += r[a] * r[b];
            }
            v[a] += r[a] * p.z as f64;
        }
    }
    solve3(m, v).map(|s| Plane {
        a: s[0],
        b: s[1],
        c: s[2],
    })
}

fn solve3(m: [[f64; 3]; 3], v: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-12 {
        return None;
    }
    let mut out = [0f64; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = v[r];
        }
        *o = det(&mc) / d;
    }
    Some(out)
}

/// Fit the road plane; `None` when there are fewer than 3 usable points.
pub fn fit_plane(points: &[Point], p: &RansacParams) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let stride = (points.len() / p.score_points.max(1)).max(1);
    let score: Vec<usize> = (0..points.len()).step_by(stride).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..p.iterations {
        let t = [0; 3].map(|_| rng.random_range(0..points.len()));
        let Some(pl) = lsq(points, t.into_iter()) else {
            continue;
        };
        let n = score
            .iter()
            .filter(|&&i| {
                let q = &points[i];
                (q.z as f64 - pl.z(q.x as f64, q.y as f64)).abs() <= p.tolerance_m
            })
            .count();
        if best.is_none_or(|(b, _)| n > b) {
            best = Some((n, pl));
        }
    }
    let (_, pl) = best?;
    let inl = (0..points.len()).filter(|&i| {
        let q = &points[i];
        (q.z as f64 - pl.z(q.x as f64, q.y as f64)).abs() <= p.tolerance_m
    });
    lsq(points, inl).or(Some(pl))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_found_among_outliers() {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f32 - 20.0, j as f32 - 20.0);
                pts.push(Point {
                    x,
                    y,
                    z: -1.7 + 0.01 * x,
                    intensity: 0.0,
                    ring: 0,
                });
            }
        }
        for i in 0..300 {
            pts.push(Point {
                x: i as f32 * 0.1,
                y: 3.0,
                z: 1.0,
                intensity: 0.0,
                ring: 0,
            });
        }
        let pl = fit_plane(&pts, &RansacParams::default()).expect("a plane");
        assert!(
            (pl.a - 0.01).abs() < 1e-3 && pl.b.abs() < 1e-3 && (pl.c + 1.7).abs() < 0.01,
            "{pl:?}"
        );
    }
}
