//! Ray casting: every laser of the elevation table at every azimuth step against the scene, with
//! Gaussian range noise and random dropouts; rings are cast in parallel with per-ring seeds, so a
//! frame is the same for any thread count. Also the visible curb samples of each ring.
use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::generate::uni;
use super::scene::{HitKind, Polyline, Scene, Shape};
use crate::cloud::{LaserTable, Point};

/// The simulated sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// Laser elevations (ring 0 = lowest).
    pub table: LaserTable,
    /// Azimuth step, degrees.
    pub azimuth_step_deg: f64,
    /// Gaussian range noise σ, metres.
    pub range_noise_m: f64,
    /// Probability that a return is dropped.
    pub dropout: f64,
    /// Maximum range, metres.
    pub max_range_m: f64,
    /// Sensor height above the road under the vehicle, metres.
    pub mount_height_m: f64,
}

impl Default for SensorModel {
    /// HDL-64E-like: 64 lasers, 0.18° azimuth step (2000 per turn, ~128k rays), 2 cm noise, 3 %
    /// dropouts, 80 m range, mounted 1.73 m high (as on KITTI's car).
    fn default() -> Self {
        SensorModel {
            table: LaserTable::hdl64e(),
            azimuth_step_deg: 0.18,
            range_noise_m: 0.02,
            dropout: 0.03,
            max_range_m: 80.0,
            mount_height_m: 1.73,
        }
    }
}

/// One simulated frame: points (with rings), ground truth.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The scene.
    pub scene: Scene,
    /// Returns.
    pub points: Vec<Point>,
    /// What each return hit.
    pub hits: Vec<HitKind>,
    /// Curb lines.
    pub truth: Vec<Polyline>,
    /// Visible curb samples (x, y, ring): where a ring passes from road to the curb or barrier.
    pub visible: Vec<[f64; 3]>,
}

/// Visible curb samples of one ring: where it passes from road onto the curb or barrier (within
/// 3 azimuth steps, the non-road hit within 0.45 m of the road edge), the sample is the first
/// point of that non-road run standing at least 3 cm above the road edge (true positions, before
/// dropout, so a dropped return is a miss).
fn visible_samples(
    scene: &Scene,
    seen: &[(usize, HitKind, f64, f64, f64)],
    ring: usize,
) -> Vec<[f64; 3]> {
    let mut vis = Vec::new();
    // Near a curb: within 0.6 m behind the road edge, and not where the curb is lowered.
    let near_edge = |j: usize| {
        let (x, y) = (seen[j].2, seen[j].3);
        (-0.05..=0.6).contains(&scene.road_dist(x, y).0) && !scene.is_lowered(x, y)
    };
    let n = seen.len();
    for j in 1..n {
        let (a, b) = (&seen[j - 1], &seen[j]);
        if b.0 - a.0 > 3 || (a.1 == HitKind::Road) == (b.1 == HitKind::Road) {
            continue;
        }
        // Walk into the non-road run, away from the road.
        let (start, step): (usize, isize) = if a.1 == HitKind::Road {
            (j, 1)
        } else {
            (j - 1, -1)
        };
        if !near_edge(start) {
            continue;
        }
        let mut m = start as isize;
        for _ in 0..60 {
            if m < 0 || m >= n as isize {
                break;
            }
            let q = &seen[m as usize];
            if q.1 == HitKind::Road || !near_edge(m as usize) {
                break;
            }
            if q.4 >= 0.03 {
                vis.push([q.2, q.3, ring as f64]);
                break;
            }
            m += step;
        }
    }
    vis
}

/// Cast one ray: distance and hit kind.
fn cast(
    sc: &Scene,
    bounds: &[([f64; 2], f64)],
    d: [f64; 3],
    max_r: f64,
    slope: f64,
    step_max: f64,
) -> Option<(f64, HitKind)> {
    let h = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
    let (ux, uy) = (d[0] / h, d[1] / h);
    let mut best = (f64::INFINITY, HitKind::Object);
    for (s, &(c, r)) in sc.objects.iter().zip(bounds) {
        // Quick reject on the 2-D distance from the ray line.
        let along = c[0] * ux + c[1] * uy;
        let perp = (c[0] * uy - c[1] * ux).abs();
        if perp > r || along < -r {
            continue;
        }
        if let Some(t) = s.hit(d)
            && t < best.0
        {
            best.0 = t;
        }
    }
    let tan = d[2] / h;
    if tan < -1e-4 {
        // March along the horizontal distance s; the ray is at z = s·tan.
        let lim = (best.0 * h).min(max_r);
        let mut s = 0.5;
        let mut prev = s;
        while s <= lim {
            let (gz, _) = sc.ground(s * ux, s * uy);
            let dz = s * tan - gz;
            if dz <= 0.0 {
                let (mut a, mut b) = (prev, s);
                for _ in 0..14 {
                    let m = 0.5 * (a + b);
                    if m * tan - sc.ground(m * ux, m * uy).0 > 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                let t = b / h;
                if t < best.0 {
                    let road = sc.ground(b * ux + 1e-3 * ux, b * uy + 1e-3 * uy).1;
                    best = (t, if road { HitKind::Road } else { HitKind::Off });
                }
                break;
            }
            prev = s;
            let free = (dz - step_max).max(0.0) / (-tan + slope);
            s += free.clamp(0.15, 5.0);
        }
    }
    (best.0 * h <= max_r).then_some(best)
}

/// One ring's returns, their hit kinds and its visible curb samples.
type RingScan = (Vec<Point>, Vec<HitKind>, Vec<[f64; 3]>);

/// Ray-cast `scene` with `sensor`; `seed` fixes noise and dropouts.
pub fn scan(scene: &Scene, sensor: &SensorModel, seed: u64) -> Frame {
    let bounds: Vec<([f64; 2], f64)> = scene.objects.iter().map(Shape::bound).collect();
    let slope = scene.slope_bound();
    let step_max = scene.step_bound();
    let n_az = (360.0 / sensor.azimuth_step_deg).round().max(1.0) as usize;
    let noise = Normal::new(0.0, sensor.range_noise_m.max(1e-9)).ok();
    let rings: Vec<RingScan> = sensor
        .table
        .elevation_deg
        .par_iter()
        .enumerate()
        .map(|(ring, &el)| {
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(ring as u64 + 1)),
            );
            let (se, ce) = el.to_radians().sin_cos();
            let mut pts = Vec::with_capacity(n_az);
            let mut hits = Vec::with_capacity(n_az);
            // Every return before dropout: (azimuth step, kind, x, y, height above the road edge).
            let mut seen: Vec<(usize, HitKind, f64, f64, f64)> = Vec::with_capacity(n_az);
            let a0 = uni(&mut rng, 0.0, sensor.azimuth_step_deg).to_radians();
            for k in 0..n_az {
                let az = -PI + a0 + k as f64 * sensor.azimuth_step_deg.to_radians();
                let d = [ce * az.cos(), ce * az.sin(), se];
                let hit = cast(scene, &bounds, d, sensor.max_range_m, slope, step_max);
                let drop = rng.random_bool(sensor.dropout.clamp(0.0, 1.0));
                let Some((t, kind)) = hit else { continue };
                let tn = t + noise.map_or(0.0, |n| n.sample(&mut rng));
                let (x, y, z) = (d[0] * tn, d[1] * tn, d[2] * tn);
                let (tx, ty) = (d[0] * t, d[1] * t);
                seen.push((k, kind, tx, ty, d[2] * t - scene.smooth(tx, ty)));
                if drop {
                    continue;
                }
                pts.push(Point {
                    x: x as f32,
                    y: y as f32,
                    z: z as f32,
                    intensity: if kind == HitKind::Road { 0.2 } else { 0.5 },
                    ring: ring as u16,
                });
                hits.push(kind);
            }
            let vis = visible_samples(scene, &seen, ring);
            (pts, hits, vis)
        })
        .collect();
    let mut f = Frame {
        scene: scene.clone(),
        points: Vec::new(),
        hits: Vec::new(),
        truth: scene.truth(sensor.max_range_m),
        visible: Vec::new(),
    };
    for (p, h, v) in rings {
        f.points.extend(p);
        f.hits.extend(h);
        f.visible.extend(v);
    }
    f
}
