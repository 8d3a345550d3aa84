//! Synthetic HDL-64E-like scans with ground truth. A seeded scene (urban: curbs 0.05–0.20 m over
//! a crowned, tilted, hilly road, straight, curved or with an intersection, parked cars,
//! pedestrians, poles, trees, bushes, buildings; highway: wide road with 0.5–1.0 m barriers and
//! traffic) is ray-cast for every laser (elevation table) and azimuth step, with Gaussian range
//! noise and random dropouts. Rings are cast in parallel with per-ring seeds, so a frame is the
//! same for any thread count. Every number computed from these scans is synthetic.
use std::f64::consts::{PI, TAU};
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use crate::cloud::{LaserTable, Point, write_atomic, write_kitti};
use crate::error::{Error, Result};

/// Scene family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Low curbs, non-planar road, clutter.
    Urban,
    /// Wide, nearly planar road with barriers.
    Highway,
}

impl SceneKind {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Urban => "urban",
            SceneKind::Highway => "highway",
        }
    }
}

/// Which scene families `simulate` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneMix {
    /// Urban only.
    Urban,
    /// Highway only.
    Highway,
    /// Alternate urban and highway.
    Mixed,
}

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

/// A road strip: the set of points within `half_width` of a centre line.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Strip {
    /// Straight centre line through `p` with unit direction `d`.
    Line {
        /// A point on the line, metres.
        p: [f64; 2],
        /// Unit direction.
        d: [f64; 2],
        /// Half width, metres.
        half_width: f64,
    },
    /// Circular centre line.
    Arc {
        /// Circle centre, metres.
        c: [f64; 2],
        /// Radius, metres.
        radius: f64,
        /// Half width, metres.
        half_width: f64,
    },
}

impl Strip {
    /// Distance of (x, y) from the centre line and the half width.
    fn dist(&self, x: f64, y: f64) -> (f64, f64) {
        match *self {
            Strip::Line { p, d, half_width } => {
                (((x - p[0]) * d[1] - (y - p[1]) * d[0]).abs(), half_width)
            }
            Strip::Arc {
                c,
                radius,
                half_width,
            } => (
                (((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt() - radius).abs(),
                half_width,
            ),
        }
    }

    /// The two edges (offset ±half width), sampled every `step` metres within `extent` of the
    /// origin.
    fn edges(&self, extent: f64, step: f64) -> [Vec<[f64; 2]>; 2] {
        match *self {
            Strip::Line { p, d, half_width } => {
                let nrm = [-d[1], d[0]];
                let t0 = -(p[0] * d[0] + p[1] * d[1]);
                let n = (2.0 * extent / step) as usize;
                [1.0, -1.0].map(|s| {
                    (0..=n)
                        .map(|i| {
                            let t = t0 - extent + i as f64 * step;
                            [
                                p[0] + t * d[0] + s * half_width * nrm[0],
                                p[1] + t * d[1] + s * half_width * nrm[1],
                            ]
                        })
                        .collect()
                })
            }
            Strip::Arc {
                c,
                radius,
                half_width,
            } => [radius - half_width, radius + half_width].map(|rr| {
                let n = ((TAU * rr / step) as usize).max(8);
                (0..=n)
                    .map(|i| {
                        let a = i as f64 * TAU / n as f64;
                        [c[0] + rr * a.cos(), c[1] + rr * a.sin()]
                    })
                    .collect()
            }),
        }
    }
}

/// A solid object.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "shape", rename_all = "lowercase")]
pub enum Shape {
    /// Box with a vertical axis, footprint centre `c`, heading `yaw` (radians), half sizes `h`.
    Box {
        /// Footprint centre, metres.
        c: [f64; 2],
        /// Heading, radians.
        yaw: f64,
        /// Half length and half width, metres.
        h: [f64; 2],
        /// Bottom z, metres (sensor frame).
        z0: f64,
        /// Top z, metres.
        z1: f64,
    },
    /// Vertical cylinder.
    Cylinder {
        /// Axis position, metres.
        c: [f64; 2],
        /// Radius, metres.
        r: f64,
        /// Bottom z, metres.
        z0: f64,
        /// Top z, metres.
        z1: f64,
    },
    /// Sphere.
    Sphere {
        /// Centre, metres.
        c: [f64; 3],
        /// Radius, metres.
        r: f64,
    },
}

impl Shape {
    fn bound(&self) -> ([f64; 2], f64) {
        match *self {
            Shape::Box { c, h, .. } => (c, (h[0] * h[0] + h[1] * h[1]).sqrt()),
            Shape::Cylinder { c, r, .. } => (c, r),
            Shape::Sphere { c, r } => ([c[0], c[1]], r),
        }
    }

    /// Ray (from the origin, unit direction `d`) distance to the shape, if hit.
    fn hit(&self, d: [f64; 3]) -> Option<f64> {
        match *self {
            Shape::Box { c, yaw, h, z0, z1 } => {
                let (s, co) = yaw.sin_cos();
                // Into box coordinates.
                let o = [-c[0] * co - c[1] * s, c[0] * s - c[1] * co, 0.0];
                let dl = [d[0] * co + d[1] * s, -d[0] * s + d[1] * co, d[2]];
                let lo = [-h[0], -h[1], z0];
                let hi = [h[0], h[1], z1];
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                for k in 0..3 {
                    if dl[k].abs() < 1e-12 {
                        if o[k] < lo[k] || o[k] > hi[k] {
                            return None;
                        }
                    } else {
                        let a = (lo[k] - o[k]) / dl[k];
                        let b = (hi[k] - o[k]) / dl[k];
                        t0 = t0.max(a.min(b));
                        t1 = t1.min(a.max(b));
                    }
                }
                (t0 <= t1 && t0 > 0.0).then_some(t0)
            }
            Shape::Cylinder { c, r, z0, z1 } => {
                let a = d[0] * d[0] + d[1] * d[1];
                if a < 1e-12 {
                    return None;
                }
                let b = -2.0 * (d[0] * c[0] + d[1] * c[1]);
                let cc = c[0] * c[0] + c[1] * c[1] - r * r;
                let disc = b * b - 4.0 * a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let z = t * d[2];
                (t > 0.0 && z >= z0 && z <= z1).then_some(t)
            }
            Shape::Sphere { c, r } => {
                let b = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
                let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - r * r;
                let disc = b * b - cc;
                if disc < 0.0 {
                    return None;
                }
                let t = b - disc.sqrt();
                (t > 0.0).then_some(t)
            }
        }
    }
}

/// A ground-truth curb line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Polyline {
    /// Vertices (x, y), metres, sensor frame.
    pub points: Vec<[f64; 2]>,
    /// Curb (or barrier) height above the road, metres.
    pub height_m: f64,
}

/// A synthetic scene in the sensor frame (the sensor at the origin, 1.73 m above the road).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scene {
    /// Family.
    pub kind: SceneKind,
    /// Layout: `straight`, `curved` or `intersection`.
    pub layout: String,
    /// Road strips (their union is the road).
    pub strips: Vec<Strip>,
    /// Step from road to sidewalk, metres (0 on highways: a flat verge behind barriers).
    pub curb_height_m: f64,
    /// Barrier height, metres (0 in urban scenes).
    pub barrier_height_m: f64,
    /// Crown: the road centre is this much higher than its edges, metres.
    pub crown_m: f64,
    /// Plane tilt (dz/dx, dz/dy).
    pub tilt: [f64; 2],
    /// Hills: (amplitude m, wave number x 1/m, wave number y 1/m, phase rad).
    pub hills: Vec<[f64; 4]>,
    /// Height offset making the road under the sensor exactly −mount height, metres.
    pub offset_m: f64,
    /// Objects.
    pub objects: Vec<Shape>,
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HitKind {
    /// The road surface.
    Road,
    /// Ground outside the road (curb face, sidewalk, verge).
    Off,
    /// An object.
    Object,
}

impl Scene {
    /// Signed distance to the road edge (negative on the road) and the centre-line distance
    /// relative to the half width of the nearest strip (0 at the centre, 1 at the edge).
    fn road_dist(&self, x: f64, y: f64) -> (f64, f64) {
        let mut best = (f64::INFINITY, 1.0);
        for s in &self.strips {
            let (d, w) = s.dist(x, y);
            if d - w < best.0 {
                best = (d - w, d / w);
            }
        }
        best
    }

    /// Road height at the edge (no crown, no curb) at (x, y), metres.
    pub fn smooth(&self, x: f64, y: f64) -> f64 {
        let mut z = self.offset_m + self.tilt[0] * x + self.tilt[1] * y;
        for h in &self.hills {
            z += h[0] * (h[1] * x + h[2] * y + h[3]).sin();
        }
        z
    }

    /// Ground height at (x, y), metres (sensor frame), and whether it is road.
    pub fn ground(&self, x: f64, y: f64) -> (f64, bool) {
        let (d, u) = self.road_dist(x, y);
        let z = self.smooth(x, y);
        if d < 0.0 {
            (z + self.crown_m * (1.0 - u * u), true)
        } else {
            (z + self.curb_height_m, false)
        }
    }

    fn slope_bound(&self) -> f64 {
        let mut s = self.tilt[0].abs() + self.tilt[1].abs();
        for h in &self.hills {
            s += h[0].abs() * (h[1].abs() + h[2].abs());
        }
        let wmin = self.strips.iter().map(|s| match s {
            Strip::Line { half_width, .. } | Strip::Arc { half_width, .. } => *half_width,
        });
        s + 2.0 * self.crown_m / wmin.fold(f64::INFINITY, f64::min).max(1.0)
    }

    /// Ground-truth curb lines within `extent` metres (a box) of the sensor: the strip edges,
    /// minus the parts inside another strip.
    pub fn truth(&self, extent: f64) -> Vec<Polyline> {
        let h = if self.kind == SceneKind::Highway {
            self.barrier_height_m
        } else {
            self.curb_height_m
        };
        let mut out = Vec::new();
        for (i, s) in self.strips.iter().enumerate() {
            for edge in s.edges(extent, 0.25) {
                let mut cur: Vec<[f64; 2]> = Vec::new();
                for p in edge {
                    let inside = p[0].abs() > extent
                        || p[1].abs() > extent
                        || self.strips.iter().enumerate().any(|(j, o)| {
                            j != i && {
                                let (d, w) = o.dist(p[0], p[1]);
                                d < w - 1e-6
                            }
                        });
                    if inside {
                        if cur.len() > 1 {
                            out.push(Polyline {
                                points: std::mem::take(&mut cur),
                                height_m: h,
                            });
                        }
                        cur.clear();
                    } else {
                        cur.push(p);
                    }
                }
                if cur.len() > 1 {
                    out.push(Polyline {
                        points: cur,
                        height_m: h,
                    });
                }
            }
        }
        out
    }
}

fn uni(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..b)
}

/// Draw a scene of `kind` from `rng`; the sensor is on the road at the origin, heading +x.
pub fn random_scene(kind: SceneKind, rng: &mut ChaCha8Rng, mount_height_m: f64) -> Scene {
    let urban = kind == SceneKind::Urban;
    let w = if urban {
        uni(rng, 3.5, 7.0)
    } else {
        uni(rng, 7.0, 12.0)
    };
    // The vehicle drives in a lane right of the centre line.
    let lane = if urban {
        uni(rng, 0.3, 0.6) * w
    } else {
        uni(rng, 0.2, 0.7) * w
    };
    let pick = rng.random_range(0..10);
    let layout = if urban {
        match pick {
            0..=3 => "straight",
            4..=6 => "curved",
            _ => "intersection",
        }
    } else if pick < 6 {
        "straight"
    } else {
        "curved"
    };
    let mut strips = Vec::new();
    match layout {
        "curved" => {
            let r = if urban {
                uni(rng, 25.0, 80.0)
            } else {
                uni(rng, 150.0, 600.0)
            };
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            // Centre line passes `lane` to the left of the sensor.
            strips.push(Strip::Arc {
                c: [0.0, side * r],
                radius: r - side * lane,
                half_width: w,
            });
        }
        _ => {
            let yaw = uni(rng, -0.05, 0.05);
            let d = [yaw.cos(), yaw.sin()];
            strips.push(Strip::Line {
                p: [-lane * d[1], lane * d[0]],
                d,
                half_width: w,
            });
            if layout == "intersection" {
                let x = uni(rng, 10.0, 25.0) * if rng.random_bool(0.7) { 1.0 } else { -1.0 };
                let a = PI / 2.0 + uni(rng, -0.2, 0.2);
                strips.push(Strip::Line {
                    p: [x, 0.0],
                    d: [a.cos(), a.sin()],
                    half_width: uni(rng, 3.5, 6.0),
                });
            }
        }
    }
    let curb_height_m = if urban { uni(rng, 0.05, 0.20) } else { 0.0 };
    let barrier_height_m = if urban { 0.0 } else { uni(rng, 0.5, 1.0) };
    let crown_m = if urban {
        uni(rng, 0.05, 0.15)
    } else {
        uni(rng, 0.0, 0.04)
    };
    let tilt = if urban {
        [uni(rng, -0.03, 0.03), uni(rng, -0.02, 0.02)]
    } else {
        [uni(rng, -0.02, 0.02), uni(rng, -0.01, 0.01)]
    };
    let n_hills = if urban { 2 } else { 1 };
    let hills = (0..n_hills)
        .map(|_| {
            let amp = if urban {
                uni(rng, 0.1, 0.4)
            } else {
                uni(rng, 0.0, 0.15)
            };
            let lam = if urban {
                uni(rng, 40.0, 100.0)
            } else {
                uni(rng, 100.0, 250.0)
            };
            let dir = uni(rng, 0.0, TAU);
            [
                amp,
                TAU / lam * dir.cos(),
                TAU / lam * dir.sin(),
                uni(rng, 0.0, TAU),
            ]
        })
        .collect();
    let mut sc = Scene {
        kind,
        layout: layout.to_string(),
        strips,
        curb_height_m,
        barrier_height_m,
        crown_m,
        tilt,
        hills,
        offset_m: 0.0,
        objects: Vec::new(),
    };
    level(&mut sc, mount_height_m);
    place_objects(&mut sc, rng);
    sc
}

/// The sensor frame is the vehicle's, and the vehicle sits on the road: cancel the road's grade
/// and cross slope under the wheels (±1.4 m) and put the road there at −mount height.
pub fn level(sc: &mut Scene, mount_height_m: f64) {
    let e = 1.4;
    let gx = (sc.ground(e, 0.0).0 - sc.ground(-e, 0.0).0) / (2.0 * e);
    let gy = (sc.ground(0.0, e * 0.6).0 - sc.ground(0.0, -e * 0.6).0) / (2.0 * e * 0.6);
    sc.tilt[0] -= gx;
    sc.tilt[1] -= gy;
    let (g0, _) = sc.ground(0.0, 0.0);
    sc.offset_m -= mount_height_m + g0;
}

/// Positions along the strips' edges: (x, y, unit tangent, unit normal pointing off-road).
fn edge_frames(sc: &Scene, extent: f64, step: f64) -> Vec<([f64; 2], [f64; 2], [f64; 2])> {
    let mut v = Vec::new();
    for s in &sc.strips {
        for e in s.edges(extent, step) {
            for w in e.windows(2) {
                let (a, b) = (w[0], w[1]);
                if a[0].abs() > extent || a[1].abs() > extent {
                    continue;
                }
                let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2))
                    .sqrt()
                    .max(1e-9);
                let t = [(b[0] - a[0]) / l, (b[1] - a[1]) / l];
                let mut n = [-t[1], t[0]];
                // Make the normal point away from the road.
                let probe = [a[0] + 0.5 * n[0], a[1] + 0.5 * n[1]];
                if sc.road_dist(probe[0], probe[1]).0 < 0.0 {
                    n = [-n[0], -n[1]];
                }
                v.push((a, t, n));
            }
        }
    }
    v
}

fn place_objects(sc: &mut Scene, rng: &mut ChaCha8Rng) {
    let urban = sc.kind == SceneKind::Urban;
    let ext = 70.0;
    let mut obj = Vec::new();
    let g = |sc: &Scene, x: f64, y: f64| sc.ground(x, y).0;
    if urban {
        let sidewalk = uni(rng, 2.5, 5.0);
        // Buildings along the edges, with gaps.
        for (p, t, n) in edge_frames(sc, ext, 12.0) {
            if !rng.random_bool(0.75) {
                continue;
            }
            let depth = 8.0;
            let half_len = uni(rng, 4.0, 6.0);
            let c = [
                p[0] + n[0] * (sidewalk + depth / 2.0),
                p[1] + n[1] * (sidewalk + depth / 2.0),
            ];
            // Keep the footprint off every road and its sidewalk.
            let corners = [
                (-1.0, -1.0),
                (-1.0, 1.0),
                (1.0, -1.0),
                (1.0, 1.0),
                (0.0, -1.0),
                (0.0, 1.0),
            ];
            let ok = corners.iter().all(|&(a, b)| {
                let x = c[0] + a * half_len * t[0] + b * depth / 2.0 * n[0];
                let y = c[1] + a * half_len * t[1] + b * depth / 2.0 * n[1];
                sc.road_dist(x, y).0 > sidewalk - 0.5
            });
            if ok {
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Box {
                    c,
                    yaw: t[1].atan2(t[0]),
                    h: [half_len, depth / 2.0],
                    z0: z - 1.0,
                    z1: z + uni(rng, 6.0, 15.0),
                });
            }
        }
        let frames = edge_frames(sc, 45.0, 1.0);
        let pick = |rng: &mut ChaCha8Rng| {
            frames[rng
                .random_range(0..frames.len().max(1))
                .min(frames.len().saturating_sub(1))]
        };
        if !frames.is_empty() {
            // Parked cars on the road beside the curb.
            for _ in 0..rng.random_range(1..5) {
                let (p, t, n) = pick(rng);
                let off = 1.1;
                let c = [p[0] - n[0] * off, p[1] - n[1] * off];
                if c[0].abs() < 4.0 && c[1].abs() < 3.0 {
                    continue;
                }
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Box {
                    c,
                    yaw: t[1].atan2(t[0]),
                    h: [2.25, 0.9],
                    z0: z + 0.18,
                    z1: z + uni(rng, 1.4, 1.7),
                });
            }
            // Poles and trees on the sidewalk, bushes behind them.
            for _ in 0..rng.random_range(3..9) {
                let (p, _, n) = pick(rng);
                let o = uni(rng, 0.5, 1.2);
                let c = [p[0] + n[0] * o, p[1] + n[1] * o];
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Cylinder {
                    c,
                    r: 0.1,
                    z0: z - 0.5,
                    z1: z + uni(rng, 4.0, 8.0),
                });
            }
            for _ in 0..rng.random_range(2..7) {
                let (p, _, n) = pick(rng);
                let o = uni(rng, 1.0, 2.0).min(sidewalk - 0.5);
                let c = [p[0] + n[0] * o, p[1] + n[1] * o];
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Cylinder {
                    c,
                    r: 0.15,
                    z0: z - 0.5,
                    z1: z + 3.0,
                });
                obj.push(Shape::Sphere {
                    c: [c[0], c[1], z + uni(rng, 3.8, 4.8)],
                    r: uni(rng, 1.5, 2.5),
                });
            }
            for _ in 0..rng.random_range(2..7) {
                let (p, _, n) = pick(rng);
                let o = uni(rng, 1.5, sidewalk.max(1.6));
                let c = [p[0] + n[0] * o, p[1] + n[1] * o];
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Sphere {
                    c: [c[0], c[1], z + 0.2],
                    r: uni(rng, 0.5, 0.9),
                });
            }
            // Pedestrians: on sidewalks and crossing the road.
            for _ in 0..rng.random_range(2..7) {
                let (p, _, n) = pick(rng);
                let o = if rng.random_bool(0.7) {
                    uni(rng, 0.6, 2.5)
                } else {
                    -uni(rng, 1.0, 4.0)
                };
                let c = [p[0] + n[0] * o, p[1] + n[1] * o];
                if c[0].abs() < 3.0 && c[1].abs() < 2.0 {
                    continue;
                }
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Cylinder {
                    c,
                    r: 0.25,
                    z0: z,
                    z1: z + uni(rng, 1.5, 1.9),
                });
            }
        }
    } else {
        // Barriers: 2 m chord boxes along both edges, 0.4 m thick, just off the road.
        for (p, t, n) in edge_frames(sc, ext, 2.0) {
            let c = [p[0] + n[0] * 0.2 + t[0], p[1] + n[1] * 0.2 + t[1]];
            let z = g(sc, p[0], p[1]);
            obj.push(Shape::Box {
                c,
                yaw: t[1].atan2(t[0]),
                h: [1.02, 0.2],
                z0: z - 0.5,
                z1: z + sc.barrier_height_m,
            });
        }
        let frames = edge_frames(sc, 60.0, 1.0);
        if !frames.is_empty() {
            for _ in 0..rng.random_range(2..7) {
                let (p, t, n) = frames[rng.random_range(0..frames.len())];
                let o = uni(rng, 2.0, 10.0);
                let c = [p[0] - n[0] * o, p[1] - n[1] * o];
                if sc.road_dist(c[0], c[1]).0 > -1.5 || (c[0].abs() < 6.0 && c[1].abs() < 2.5) {
                    continue;
                }
                let truck = rng.random_bool(0.25);
                let z = g(sc, c[0], c[1]);
                let (hl, hw, ht) = if truck {
                    (6.0, 1.25, 3.8)
                } else {
                    (2.25, 0.9, 1.5)
                };
                obj.push(Shape::Box {
                    c,
                    yaw: t[1].atan2(t[0]),
                    h: [hl, hw],
                    z0: z + 0.25,
                    z1: z + ht,
                });
            }
            for _ in 0..rng.random_range(4..12) {
                let (p, _, n) = frames[rng.random_range(0..frames.len())];
                let o = uni(rng, 3.0, 8.0);
                let c = [p[0] + n[0] * o, p[1] + n[1] * o];
                let z = g(sc, c[0], c[1]);
                obj.push(Shape::Cylinder {
                    c,
                    r: 0.2,
                    z0: z - 0.5,
                    z1: z + 3.0,
                });
                obj.push(Shape::Sphere {
                    c: [c[0], c[1], z + 4.0],
                    r: uni(rng, 1.5, 3.0),
                });
            }
        }
    }
    sc.objects = obj;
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
    let near_edge = |j: usize| (-0.05..=0.6).contains(&scene.road_dist(seen[j].2, seen[j].3).0);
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
    let step_max = scene.curb_height_m.max(0.0);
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

/// Ground-truth file of one frame (`truth/NNNNNN.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Truth {
    /// Always true: this frame is simulated.
    pub synthetic: bool,
    /// Scene family.
    pub scene: SceneKind,
    /// Layout.
    pub layout: String,
    /// Curb (or barrier) height, metres.
    pub curb_height_m: f64,
    /// Curb lines, sensor frame.
    pub polylines: Vec<Polyline>,
    /// Visible curb samples (x, y, ring).
    pub visible: Vec<[f64; 3]>,
    /// Frame seed.
    pub seed: u64,
    /// Points in the scan.
    pub points: usize,
}

/// Manifest of a simulated directory (`scenes.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Always true.
    pub synthetic: bool,
    /// Base seed.
    pub seed: u64,
    /// Frames: (stem, scene).
    pub frames: Vec<(String, SceneKind)>,
    /// Sensor: laser elevations, degrees.
    pub elevation_deg: Vec<f64>,
    /// Sensor: azimuth step, degrees.
    pub azimuth_step_deg: f64,
}

/// Frame seed of frame `i` under base seed `seed`.
pub fn frame_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407u64.wrapping_mul(i as u64 + 1))
}

/// Simulate frame `i`.
pub fn simulate_frame(seed: u64, i: usize, mix: SceneMix, sensor: &SensorModel) -> Frame {
    let kind = match mix {
        SceneMix::Urban => SceneKind::Urban,
        SceneMix::Highway => SceneKind::Highway,
        SceneMix::Mixed => {
            if i.is_multiple_of(2) {
                SceneKind::Urban
            } else {
                SceneKind::Highway
            }
        }
    };
    let fs = frame_seed(seed, i);
    let mut rng = ChaCha8Rng::seed_from_u64(fs);
    let sc = random_scene(kind, &mut rng, sensor.mount_height_m);
    scan(&sc, sensor, fs ^ 0xA5A5)
}

/// Write `frames` simulated frames into `dir` (`velodyne/NNNNNN.bin`, `truth/NNNNNN.json`,
/// `scenes.json`); `progress(i)` is called after each frame.
pub fn write_dataset(
    dir: &Path,
    frames: usize,
    seed: u64,
    mix: SceneMix,
    sensor: &SensorModel,
    mut progress: impl FnMut(usize),
) -> Result<Manifest> {
    let vel = dir.join("velodyne");
    let tru = dir.join("truth");
    for d in [&vel, &tru] {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let mut m = Manifest {
        synthetic: true,
        seed,
        frames: Vec::new(),
        elevation_deg: sensor.table.elevation_deg.clone(),
        azimuth_step_deg: sensor.azimuth_step_deg,
    };
    for i in 0..frames {
        let f = simulate_frame(seed, i, mix, sensor);
        let stem = format!("{i:06}");
        write_kitti(&vel.join(format!("{stem}.bin")), &f.points)?;
        let t = Truth {
            synthetic: true,
            scene: f.scene.kind,
            layout: f.scene.layout.clone(),
            curb_height_m: if f.scene.kind == SceneKind::Highway {
                f.scene.barrier_height_m
            } else {
                f.scene.curb_height_m
            },
            polylines: f.truth.clone(),
            visible: f.visible.clone(),
            seed: frame_seed(seed, i),
            points: f.points.len(),
        };
        write_json(&tru.join(format!("{stem}.json")), &t)?;
        m.frames.push((stem, f.scene.kind));
        progress(i + 1);
    }
    write_json(&dir.join("scenes.json"), &m)?;
    Ok(m)
}

/// Write `v` as pretty JSON atomically.
pub fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    let s = serde_json::to_vec_pretty(v).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        source: e,
    })?;
    write_atomic(path, &s)
}

/// Read a JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&b).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        source: e,
    })
}

/// A flat road along x with one straight curb of `curb_h` metres at `y = curb_y` (left side,
/// no other objects): the known-answer scene of the tests.
pub fn flat_one_curb(curb_y: f64, curb_h: f64, mount_height_m: f64) -> Scene {
    // One strip whose right edge is far away, so only the left edge (y = curb_y) is a curb.
    let hw = 500.0;
    Scene {
        kind: SceneKind::Urban,
        layout: "straight".into(),
        strips: vec![Strip::Line {
            p: [0.0, curb_y - hw],
            d: [1.0, 0.0],
            half_width: hw,
        }],
        curb_height_m: curb_h,
        barrier_height_m: 0.0,
        crown_m: 0.0,
        tilt: [0.0, 0.0],
        hills: Vec::new(),
        offset_m: -mount_height_m,
        objects: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_sensor() -> SensorModel {
        SensorModel {
            table: LaserTable::uniform(16, -24.0, -2.0),
            azimuth_step_deg: 1.0,
            ..SensorModel::default()
        }
    }

    #[test]
    fn same_seed_same_frame() {
        let s = small_sensor();
        let a = simulate_frame(7, 0, SceneMix::Urban, &s);
        let b = simulate_frame(7, 0, SceneMix::Urban, &s);
        assert_eq!(a.points, b.points);
        let c = simulate_frame(8, 0, SceneMix::Urban, &s);
        assert_ne!(a.points, c.points);
    }

    #[test]
    fn flat_ground_points_lie_on_the_road() {
        let sc = flat_one_curb(50.0, 0.1, 1.73);
        let s = SensorModel {
            range_noise_m: 0.0,
            dropout: 0.0,
            ..small_sensor()
        };
        let f = scan(&sc, &s, 1);
        assert!(!f.points.is_empty());
        for (p, h) in f.points.iter().zip(&f.hits) {
            if *h == HitKind::Road {
                assert!((p.z + 1.73).abs() < 1e-3, "{p:?}");
            }
        }
    }

    #[test]
    fn curb_is_seen_where_rings_cross_it() {
        let sc = flat_one_curb(6.0, 0.15, 1.73);
        let s = SensorModel {
            range_noise_m: 0.0,
            dropout: 0.0,
            ..small_sensor()
        };
        let f = scan(&sc, &s, 1);
        assert!(f.visible.len() >= 16, "{}", f.visible.len());
        for v in &f.visible {
            assert!((v[1] - 6.0).abs() < 0.5, "{v:?}");
        }
        assert_eq!(f.truth.len(), 1);
        assert!(f.truth[0].points.iter().all(|p| (p[1] - 6.0).abs() < 1e-9));
    }

    #[test]
    fn box_and_cylinder_hits() {
        let b = Shape::Box {
            c: [10.0, 0.0],
            yaw: 0.3,
            h: [1.0, 1.0],
            z0: -2.0,
            z1: 2.0,
        };
        let t = b.hit([1.0, 0.0, 0.0]);
        assert!(t.is_some_and(|t| t > 8.5 && t < 9.5), "{t:?}");
        let c = Shape::Cylinder {
            c: [0.0, 5.0],
            r: 0.5,
            z0: -1.0,
            z1: 1.0,
        };
        assert!(
            c.hit([0.0, 1.0, 0.0])
                .is_some_and(|t| (t - 4.5).abs() < 1e-9)
        );
        assert!(c.hit([0.0, -1.0, 0.0]).is_none());
    }
}
