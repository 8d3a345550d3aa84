//! The scene model: road strips (crowned, tilted, hilly ground), curb and barrier heights,
//! objects (boxes, cylinders), the ground height at a point, the true curb lines, and the
//! known-answer scene of the tests.
use std::f64::consts::TAU;

/// Scene family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Low curbs, non-planar road, clutter.
    Urban,
    /// Wide, nearly planar road with barriers.
    Highway,
    /// A residential street: curbs lowered at driveways and kerb ramps, a rough grass verge
    /// behind the curb, garden walls and hedges, cars parked along the curb.
    Residential,
}

impl SceneKind {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Urban => "urban",
            SceneKind::Highway => "highway",
            SceneKind::Residential => "residential",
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
    pub(crate) fn dist(&self, x: f64, y: f64) -> (f64, f64) {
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

    /// Which edge of the strip (x, y) lies towards (+1 or −1, as [`Lowered::side`]) and how far
    /// along it, metres: along a line's direction, or an arc's angle times its radius.
    pub fn along(&self, x: f64, y: f64) -> (i8, f64) {
        match *self {
            Strip::Line { p, d, .. } => {
                let cross = (x - p[0]) * d[1] - (y - p[1]) * d[0];
                (
                    if cross >= 0.0 { 1 } else { -1 },
                    (x - p[0]) * d[0] + (y - p[1]) * d[1],
                )
            }
            Strip::Arc { c, radius, .. } => {
                let r = (x - c[0]).hypot(y - c[1]);
                (
                    if r >= radius { 1 } else { -1 },
                    radius * (y - c[1]).atan2(x - c[0]),
                )
            }
        }
    }

    /// The two edges (offset ±half width), sampled every `step` metres within `extent` of the
    /// origin.
    pub fn edges(&self, extent: f64, step: f64) -> [Vec<[f64; 2]>; 2] {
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
    pub(crate) fn bound(&self) -> ([f64; 2], f64) {
        match *self {
            Shape::Box { c, h, .. } => (c, (h[0] * h[0] + h[1] * h[1]).sqrt()),
            Shape::Cylinder { c, r, .. } => (c, r),
            Shape::Sphere { c, r } => ([c[0], c[1]], r),
        }
    }

    /// Ray (from the origin, unit direction `d`) distance to the shape, if hit.
    pub(crate) fn hit(&self, d: [f64; 3]) -> Option<f64> {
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

/// A stretch of one strip edge where the curb is lowered (a driveway, a kerb ramp): a lip
/// `lip_m` above the road at the edge, rising straight to the sidewalk's height over `ramp_m`
/// behind it. It is no curb: the ground truth leaves it out.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lowered {
    /// Index of the strip in [`Scene::strips`].
    pub strip: usize,
    /// Which of its edges ([`Strip::along`]'s side: +1 or −1).
    pub side: i8,
    /// Start along the edge, metres ([`Strip::along`]'s coordinate).
    pub from_m: f64,
    /// End along the edge, metres.
    pub to_m: f64,
    /// Height of the lowered curb above the road, metres.
    pub lip_m: f64,
    /// Depth of the ramp behind the edge, metres.
    pub ramp_m: f64,
}

/// A rough verge (grass, soil) behind the curb, from `from_m` to `to_m` off the road edge: its
/// surface lies `offset_m` from the sidewalk's height, plus bumps. Lowered stretches are paved
/// across it (driveways).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verge {
    /// Start behind the road edge, metres.
    pub from_m: f64,
    /// End behind the road edge, metres.
    pub to_m: f64,
    /// Mean height relative to the sidewalk, metres.
    pub offset_m: f64,
    /// Bumps: (amplitude m, wave number x 1/m, wave number y 1/m, phase rad).
    pub bumps: Vec<[f64; 4]>,
}

impl Verge {
    /// Height of the verge relative to the sidewalk at (x, y), metres.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let mut z = self.offset_m;
        for b in &self.bumps {
            z += b[0] * (b[1] * x + b[2] * y + b[3]).sin();
        }
        z
    }

    /// Whether a point `d` metres behind the road edge lies on the verge.
    pub fn covers(&self, d: f64) -> bool {
        (self.from_m..self.to_m).contains(&d)
    }

    /// The largest |height| the verge reaches, metres.
    pub fn reach_m(&self) -> f64 {
        self.offset_m.abs() + self.bumps.iter().map(|b| b[0].abs()).sum::<f64>()
    }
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
    /// Lowered stretches of curb (residential scenes).
    #[serde(default)]
    pub lowered: Vec<Lowered>,
    /// A verge behind the curb (residential scenes).
    #[serde(default)]
    pub verge: Option<Verge>,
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
    pub fn road_dist(&self, x: f64, y: f64) -> (f64, f64) {
        let (d, u, _) = self.nearest(x, y);
        (d, u)
    }

    /// [`Scene::road_dist`] and the index of that nearest strip.
    fn nearest(&self, x: f64, y: f64) -> (f64, f64, usize) {
        let mut best = (f64::INFINITY, 1.0, 0);
        for (i, s) in self.strips.iter().enumerate() {
            let (d, w) = s.dist(x, y);
            if d - w < best.0 {
                best = (d - w, d / w, i);
            }
        }
        best
    }

    /// The lowered stretch of strip `strip`'s edge that (x, y) lies beside, if any.
    fn lowered_on(&self, strip: usize, x: f64, y: f64) -> Option<&Lowered> {
        if self.lowered.is_empty() {
            return None;
        }
        let (side, t) = self.strips[strip].along(x, y);
        self.lowered
            .iter()
            .find(|l| l.strip == strip && l.side == side && (l.from_m..=l.to_m).contains(&t))
    }

    /// Whether (x, y) lies beside a lowered stretch of the nearest road edge (no curb there).
    pub fn is_lowered(&self, x: f64, y: f64) -> bool {
        let (_, _, i) = self.nearest(x, y);
        self.lowered_on(i, x, y).is_some()
    }

    /// The largest jump of the ground anywhere, metres: the curb, and the verge's reach.
    pub(crate) fn step_bound(&self) -> f64 {
        self.curb_height_m.max(0.0) + self.verge.as_ref().map_or(0.0, |v| 2.0 * v.reach_m())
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
        let (d, u, i) = self.nearest(x, y);
        let z = self.smooth(x, y);
        if d < 0.0 {
            return (z + self.crown_m * (1.0 - u * u), true);
        }
        // A lowered stretch is paved across the verge (a driveway), so no verge there.
        if let Some(l) = self.lowered_on(i, x, y) {
            let h = self.curb_height_m;
            return (
                z + l.lip_m + (h - l.lip_m) * (d / l.ramp_m.max(1e-3)).min(1.0),
                false,
            );
        }
        let mut h = self.curb_height_m;
        if let Some(v) = &self.verge
            && v.covers(d)
        {
            h += v.height(x, y);
        }
        (z + h, false)
    }

    pub(crate) fn slope_bound(&self) -> f64 {
        let mut s = self.tilt[0].abs() + self.tilt[1].abs();
        for h in &self.hills {
            s += h[0].abs() * (h[1].abs() + h[2].abs());
        }
        let wmin = self.strips.iter().map(|s| match s {
            Strip::Line { half_width, .. } | Strip::Arc { half_width, .. } => *half_width,
        });
        let ramps = self
            .lowered
            .iter()
            .map(|l| (self.curb_height_m - l.lip_m).abs() / l.ramp_m.max(1e-3))
            .fold(0.0, f64::max);
        s + 2.0 * self.crown_m / wmin.fold(f64::INFINITY, f64::min).max(1.0) + ramps
    }

    /// Ground-truth curb lines within `extent` metres (a box) of the sensor: the strip edges,
    /// minus the parts inside another strip and the lowered stretches.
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
                        || self.lowered_on(i, p[0], p[1]).is_some()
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
        lowered: Vec::new(),
        verge: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
