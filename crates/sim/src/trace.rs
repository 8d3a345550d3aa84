//! Ray casting against the scene, shared by the Leddar beams and the camera pixels so both
//! sensors see the same geometry.
use crate::scene::{Beyond, Scene, Shape, Surface};

/// Farthest distance a ray is followed, metres; beyond it the ray sees the sky/background.
pub const MAX_T: f32 = 80.0;

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray, metres.
    pub t: f32,
    /// What was hit.
    pub surface: Surface,
    /// Hit point, walker frame, metres.
    pub p: [f32; 3],
    /// Cosine of the incidence angle (ray vs surface normal), in [0, 1].
    pub cos_inc: f32,
    /// Index of the obstacle hit (meaningful for obstacle surfaces).
    pub obstacle: u8,
}

/// Cast a ray from `o` along the unit direction `r` (walker frame).
#[inline]
pub fn trace(s: &Scene, o: [f32; 3], r: [f32; 3]) -> Hit {
    let mut best = Hit {
        t: MAX_T,
        surface: Surface::Sky,
        p: [
            o[0] + r[0] * MAX_T,
            o[1] + r[1] * MAX_T,
            o[2] + r[2] * MAX_T,
        ],
        cos_inc: 0.0,
        obstacle: 0,
    };
    // Ground. The walker's origin is on the pavement side of any edge, so a ray that crosses
    // the edge line does so above pavement level: the face below the edge is never visible.
    if r[2] < -1e-6 {
        let inv = -1.0 / r[2];
        let t0 = o[2] * inv;
        if t0 < best.t {
            let p0 = [o[0] + r[0] * t0, o[1] + r[1] * t0];
            let mut surface = Surface::Pavement;
            let mut t = t0;
            let mut z = 0.0;
            if let Some(e) = &s.edge {
                let u = e.n[0] * p0[0] + e.n[1] * p0[1] - e.d;
                if u >= 0.0 {
                    match e.beyond {
                        Beyond::Concrete => {
                            surface = if u < e.band_m {
                                Surface::Concrete
                            } else {
                                Surface::Pavement
                            };
                        }
                        Beyond::Road | Beyond::LowerPavement => {
                            t = (o[2] + e.drop_m) * inv;
                            z = -e.drop_m;
                            surface = if e.beyond == Beyond::Road {
                                Surface::Road
                            } else {
                                Surface::LowerPavement
                            };
                        }
                    }
                } else if u >= -e.curb_width_m {
                    surface = Surface::CurbTop;
                }
            }
            if t < best.t {
                best = Hit {
                    t,
                    surface,
                    p: [o[0] + r[0] * t, o[1] + r[1] * t, z],
                    cos_inc: -r[2],
                    obstacle: 0,
                };
            }
        }
    }
    if let Some(w) = &s.wall {
        let nr = w.n[0] * r[0] + w.n[1] * r[1];
        if nr > 1e-6 {
            let t = (w.d - (w.n[0] * o[0] + w.n[1] * o[1])) / nr;
            if t > 0.0 && t < best.t {
                let z = o[2] + r[2] * t;
                if z <= w.height_m {
                    best = Hit {
                        t,
                        surface: Surface::Wall,
                        p: [o[0] + r[0] * t, o[1] + r[1] * t, z],
                        cos_inc: nr,
                        obstacle: 0,
                    };
                }
            }
        }
    }
    for (i, ob) in s.obstacles.iter().enumerate() {
        if let Some((t, cos_inc)) = hit_shape(&ob.shape, o, r, best.t) {
            let z = o[2] + r[2] * t;
            if z >= ob.z0 && z <= ob.z1 {
                best = Hit {
                    t,
                    surface: ob.surface,
                    p: [o[0] + r[0] * t, o[1] + r[1] * t, z],
                    cos_inc,
                    obstacle: i as u8,
                };
            }
        }
    }
    best
}

/// Nearest entry of the ray into a vertical prism closer than `t_max`: (t, cos incidence).
#[inline]
fn hit_shape(shape: &Shape, o: [f32; 3], r: [f32; 3], t_max: f32) -> Option<(f32, f32)> {
    match *shape {
        Shape::Cylinder { c, r: rad } => {
            let ox = o[0] - c[0];
            let oy = o[1] - c[1];
            let a = r[0] * r[0] + r[1] * r[1];
            if a < 1e-9 {
                return None;
            }
            let b = ox * r[0] + oy * r[1];
            let cc = ox * ox + oy * oy - rad * rad;
            let disc = b * b - a * cc;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / a;
            if t <= 0.0 || t >= t_max {
                return None;
            }
            let nx = (ox + r[0] * t) / rad;
            let ny = (oy + r[1] * t) / rad;
            Some((t, (-(nx * r[0] + ny * r[1])).clamp(0.0, 1.0)))
        }
        Shape::Box {
            c,
            t: ax,
            half_t,
            half_n,
        } => {
            let ox = o[0] - c[0];
            let oy = o[1] - c[1];
            // Slab test in the box's (along, across) axes.
            let o_t = ox * ax[0] + oy * ax[1];
            let o_n = -ox * ax[1] + oy * ax[0];
            let r_t = r[0] * ax[0] + r[1] * ax[1];
            let r_n = -r[0] * ax[1] + r[1] * ax[0];
            let mut t_in = 0.0f32;
            let mut t_out = t_max;
            let mut cos_in = 0.0f32;
            for (oc, rc, h) in [(o_t, r_t, half_t), (o_n, r_n, half_n)] {
                if rc.abs() < 1e-9 {
                    if oc.abs() > h {
                        return None;
                    }
                    continue;
                }
                let t1 = (-h - oc) / rc;
                let t2 = (h - oc) / rc;
                let (a, b) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                if a > t_in {
                    t_in = a;
                    cos_in = rc.abs();
                }
                t_out = t_out.min(b);
            }
            if t_in > 0.0 && t_in < t_out {
                Some((t_in, cos_in))
            } else {
                None
            }
        }
    }
}
