//! The pinhole camera: per-pixel ray directions computed once per configuration, procedural
//! textures (slab joints, cobble mosaic, curb stone, asphalt and markings, brick), shadows,
//! day/dusk/night light, wet sheen, leaves, motion blur and sensor noise.
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::CameraConfig;
use crate::leddar::litter_at;
use crate::scene::{Light, Marking, Pavement, Scene, Surface};
use crate::trace::{Hit, trace};
use crate::variety::CameraLook;

/// A camera with its per-pixel ray directions (camera frame: x right, y down, z forward).
#[derive(Debug, Clone)]
pub struct Camera {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// RGB output (else gray).
    pub rgb: bool,
    height_m: f32,
    pitch_deg: f32,
    noise: f32,
    dirs: Vec<[f32; 3]>,
    vignette: Vec<f32>,
    look: Option<CameraLook>,
}

/// Reusable per-thread buffers, so rendering allocates nothing per pixel or per frame.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    lum: Vec<f32>,
    tint: Vec<u8>,
    sums: Vec<f32>,
    tmp: Vec<f32>,
    /// The camera of the walk last rendered with domain variety, keyed by (seed, session).
    session_camera: Option<(u64, u64, Camera)>,
}

impl Scratch {
    /// Take the cached camera of walk (`seed`, `session`), if it is the one held.
    pub(crate) fn take_camera(&mut self, seed: u64, session: u64) -> Option<Camera> {
        match self.session_camera.take() {
            Some((a, b, c)) if a == seed && b == session => Some(c),
            _ => None,
        }
    }

    /// Keep the camera of walk (`seed`, `session`) for its next frame.
    pub(crate) fn put_camera(&mut self, seed: u64, session: u64, camera: Camera) {
        self.session_camera = Some((seed, session, camera));
    }
}

/// Tint table for RGB output, indexed by the shading's tint id.
const TINTS: [[f32; 3]; 11] = [
    [1.00, 0.98, 0.94], // 0 pavement
    [1.00, 1.00, 1.00], // 1 curb stone / neutral
    [0.96, 0.98, 1.04], // 2 asphalt
    [1.00, 1.00, 0.92], // 3 marking
    [1.03, 1.00, 0.95], // 4 concrete
    [1.30, 0.85, 0.68], // 5 brick
    [1.05, 1.00, 0.90], // 6 plaster
    [0.85, 0.95, 1.25], // 7 sky
    [1.35, 0.95, 0.50], // 8 leaf
    [0.95, 0.95, 1.10], // 9 clothing / car
    [0.90, 1.00, 1.10], // 10 facade
];

const fn hash(i: i32, j: i32, seed: u32) -> u32 {
    let mut h = (i as u32).wrapping_mul(0x8da6_b343)
        ^ (j as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^ (h >> 15)
}

/// 4096 uniform values in [0, 1): a table lookup is several times cheaper per pixel than a hash.
static NOISE: [f32; 4096] = noise_table();

const fn noise_table() -> [f32; 4096] {
    let mut t = [0.0f32; 4096];
    let mut k = 0;
    while k < 4096 {
        t[k] = (hash(k as i32, 0x51, 0x2545) >> 8) as f32 * (1.0 / 16_777_216.0);
        k += 1;
    }
    t
}

/// Value noise in [0, 1) of lattice cell (i, j) under `salt` (period 64 cells per axis).
#[inline]
pub(crate) fn noise(i: i32, j: i32, salt: u32) -> f32 {
    let idx = ((i as u32 & 63) | ((j as u32 & 63) << 6)) ^ (salt & 4095);
    NOISE[idx as usize & 4095]
}

/// floor() as an integer, branch-free, for |x| < 2^22: round-to-nearest of x − 0.5 through the
/// float mantissa (a saturating `as i32` cast costs compares and a libm `floor` a call).
#[inline]
pub(crate) fn ffloor(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23
    ((x - 0.499_999_97 + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32)
}

/// Fractional part in [0, 1).
#[inline]
fn fract(x: f32) -> f32 {
    x - ffloor(x) as f32
}

/// Per-frame lighting constants.
struct Look {
    ground: f32,
    vertical: f32,
    sky: f32,
    lamp: bool,
    gain: f32,
    wet: bool,
    leaves: f32,
    seed: u32,
    tex_t: [f32; 2],
}

impl Camera {
    /// Precompute the rays of a configuration.
    pub fn new(cfg: &CameraConfig) -> Self {
        Self::build(cfg, None)
    }

    /// A camera with its own exposure, gamma and vignetting (domain variety).
    pub fn with_look(cfg: &CameraConfig, look: CameraLook) -> Self {
        Self::build(cfg, Some(look))
    }

    fn build(cfg: &CameraConfig, look: Option<CameraLook>) -> Self {
        let w = cfg.width as usize;
        let h = cfg.height as usize;
        let f = (w as f32 / 2.0) / (cfg.hfov_deg as f32 / 2.0).to_radians().tan();
        let cx = w as f32 / 2.0;
        let cy = h as f32 / 2.0;
        let mut dirs = Vec::with_capacity(w * h);
        let mut vignette = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let dx = (x as f32 + 0.5 - cx) / f;
                let dy = (y as f32 + 0.5 - cy) / f;
                let n = (dx * dx + dy * dy + 1.0).sqrt();
                dirs.push([dx / n, dy / n, 1.0 / n]);
                // cos^3 falloff, softened.
                let c = 1.0 / n;
                vignette.push(match look {
                    None => 0.6 + 0.4 * c * c * c,
                    Some(l) => 1.0 - l.vignetting * (1.0 - c * c * c),
                });
            }
        }
        Camera {
            width: w,
            height: h,
            rgb: cfg.rgb,
            height_m: cfg.height_m as f32,
            pitch_deg: cfg.pitch_deg as f32,
            noise: cfg.noise as f32,
            dirs,
            vignette,
            look,
        }
    }

    /// Bytes per pixel of the output (1 gray, 3 RGB).
    pub fn channels(&self) -> usize {
        if self.rgb { 3 } else { 1 }
    }

    /// Render `s` into `out` (gray or RGB bytes, row-major, `width·height·channels()` long).
    pub fn render(
        &self,
        s: &Scene,
        rng: &mut ChaCha8Rng,
        scratch: &mut Scratch,
        out: &mut Vec<u8>,
    ) {
        let n = self.width * self.height;
        scratch.lum.resize(n, 0.0);
        scratch.tint.resize(n, 0);
        let beta = (self.pitch_deg + s.pitch_deg).to_radians();
        let (sb, cb) = beta.sin_cos();
        let (sr, cr) = s.roll_deg.to_radians().sin_cos();
        let fwd = [cb, 0.0, -sb];
        let right0 = [0.0f32, -1.0, 0.0];
        let down0 = [-sb, 0.0, -cb];
        let right = [
            right0[0] * cr + down0[0] * sr,
            right0[1] * cr + down0[1] * sr,
            right0[2] * cr + down0[2] * sr,
        ];
        let down = [
            down0[0] * cr - right0[0] * sr,
            down0[1] * cr - right0[1] * sr,
            down0[2] * cr - right0[2] * sr,
        ];
        let o = [0.0, 0.0, self.height_m + s.bounce_m];
        let (ground, vertical, sky, lamp, gain, noise_gain) = match s.cond.light {
            Light::Day => (1.0, 0.75, 1.0, false, 1.0, 1.0),
            Light::Dusk => (0.45, 0.35, 0.55, false, 1.5, 1.8),
            Light::Night => (0.05, 0.04, 0.06, true, 1.6, 3.5),
        };
        let look = Look {
            ground,
            vertical,
            sky,
            lamp,
            gain,
            wet: s.cond.wet,
            leaves: s.cond.leaves,
            seed: s.cond.tex_seed,
            tex_t: [-s.tex_n[1], s.tex_n[0]],
        };
        for (((d, vig), lum), tint) in self
            .dirs
            .iter()
            .zip(&self.vignette)
            .zip(scratch.lum.iter_mut())
            .zip(scratch.tint.iter_mut())
        {
            let r = [
                right[0] * d[0] + down[0] * d[1] + fwd[0] * d[2],
                right[1] * d[0] + down[1] * d[1] + fwd[1] * d[2],
                right[2] * d[0] + down[2] * d[1] + fwd[2] * d[2],
            ];
            let hit = trace(s, o, r);
            let (l, t) = shade(s, &look, &hit, r);
            *lum = l * vig;
            *tint = t;
        }
        if s.blur_px > 0 {
            self.blur_vertical(scratch, s.blur_px as usize + 1);
        }
        if let Some(lk) = &self.look {
            let inv_gamma = 1.0 / lk.gamma;
            for l in scratch.lum.iter_mut() {
                *l = (*l * lk.exposure).max(0.0).powf(inv_gamma);
            }
        }
        // Sensor noise: a fast xorshift stream seeded from the frame's ChaCha; triangular
        // distribution (sum of two uniforms) scaled to the configured standard deviation.
        let mut state: u64 = rng.random::<u64>() | 1;
        let sigma = self.noise * noise_gain * 255.0 / 0.408;
        let ch = self.channels();
        out.clear();
        out.resize(n * ch, 0);
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let a = (state & 0xffff) as f32 + ((state >> 16) & 0xffff) as f32;
            a * (1.0 / 65_536.0) - 1.0
        };
        if ch == 1 {
            for (o, l) in out.iter_mut().zip(&scratch.lum) {
                *o = (l * 255.0 + sigma * next() + 0.5).clamp(0.0, 255.0) as u8;
            }
        } else {
            for ((o, l), t) in out.chunks_exact_mut(3).zip(&scratch.lum).zip(&scratch.tint) {
                let z = sigma * next() + 0.5;
                let t = TINTS[*t as usize % TINTS.len()];
                for (oc, tc) in o.iter_mut().zip(t) {
                    *oc = (l * 255.0 * tc + z).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    /// Vertical box blur of length `k` pixels (walking forward moves the image vertically).
    fn blur_vertical(&self, sc: &mut Scratch, k: usize) {
        let (w, h) = (self.width, self.height);
        let k = k.min(h);
        sc.sums.clear();
        sc.sums.resize(w, 0.0);
        sc.tmp.clear();
        sc.tmp.resize(w * h, 0.0);
        for y in 0..k {
            for x in 0..w {
                sc.sums[x] += sc.lum[y * w + x];
            }
        }
        let inv = 1.0 / k as f32;
        for y in 0..h {
            for x in 0..w {
                sc.tmp[y * w + x] = sc.sums[x] * inv;
            }
            if y + k < h {
                for x in 0..w {
                    sc.sums[x] += sc.lum[(y + k) * w + x] - sc.lum[y * w + x];
                }
            }
        }
        std::mem::swap(&mut sc.lum, &mut sc.tmp);
    }
}

/// Pavement albedo at texture coordinates (u, v), with texture contrast faded by `fade`.
#[inline(always)]
fn pavement(kind: Pavement, base: f32, u: f32, v: f32, seed: u32, fade: f32) -> f32 {
    let tex = match kind {
        Pavement::Slabs(sz) => {
            let inv = 1.0 / sz;
            let su = u * inv;
            let sv = v * inv;
            let fi = ffloor(su);
            let fj = ffloor(sv);
            let fu = su - fi as f32;
            let fv = sv - fj as f32;
            let jw = 0.012 * inv;
            let slab = 0.9 + 0.2 * noise(fi, fj, seed);
            if (fu < jw) | (fv < jw) { 0.55 } else { slab }
        }
        Pavement::Cobbles(sz) => {
            let inv = 1.0 / sz;
            let sv = v * inv;
            let fj = ffloor(sv);
            let su = u * inv + 0.5 * (fj & 1) as f32;
            let fi = ffloor(su);
            let fu = su - fi as f32 - 0.5;
            let fv = sv - fj as f32 - 0.5;
            let dome = 1.0 - 0.6 * (fu * fu + fv * fv);
            let stone = (0.7 + 0.55 * noise(fi, fj, seed)) * dome;
            if (fu.abs() > 0.42) | (fv.abs() > 0.42) {
                0.45
            } else {
                stone
            }
        }
    };
    // Centimetre grain only where a pixel is smaller than a grain cell (near the walker).
    let grain = if fade > 0.3 {
        noise(ffloor(u * 90.0), ffloor(v * 90.0), seed ^ 0x9e37) - 0.5
    } else {
        0.0
    };
    base * (1.0 + fade * (tex - 1.0 + 0.12 * grain))
}

#[inline]
fn shade(s: &Scene, lk: &Look, hit: &Hit, r: [f32; 3]) -> (f32, u8) {
    let p = hit.p;
    let c = &s.cond;
    // Ground textures fade with distance (the pixel footprint averages them out).
    let fade = 1.0 / (1.0 + 0.12 * hit.t * hit.t);
    let lamp = if lk.lamp {
        0.3 / (1.0 + hit.t * hit.t * 0.25)
    } else {
        0.0
    };
    if hit.surface.is_ground() {
        let u = s.tex_n[0] * p[0] + s.tex_n[1] * p[1] + s.tex_u;
        let v = lk.tex_t[0] * p[0] + lk.tex_t[1] * p[1] + s.tex_v;
        let (mut albedo, mut tint) = match hit.surface {
            Surface::CurbTop => {
                let g = noise(ffloor(u * 120.0), ffloor(v * 120.0), lk.seed ^ 0xc0b) - 0.5;
                let joint = fract(v) < 0.012;
                let edge = u > -0.02;
                let mut a = c.curb_albedo * (1.0 + fade * 0.16 * g);
                if joint {
                    a *= 1.0 - 0.5 * fade;
                }
                if edge {
                    a *= 1.12;
                }
                (a, 1u8)
            }
            Surface::Road => {
                let g = if fade > 0.2 {
                    noise(ffloor(u * 70.0), ffloor(v * 70.0), lk.seed ^ 0xa5) - 0.5
                } else {
                    0.0
                };
                let patch = noise(ffloor(u * 1.4), ffloor(v * 1.4), lk.seed ^ 0x77) - 0.5;
                let mut a = c.road_albedo * (1.0 + fade * 0.45 * g + 0.15 * patch);
                let mut t = 2u8;
                let marked = match s.edge.map(|e| e.marking) {
                    Some(Marking::Line { u0, width, period }) => {
                        u >= u0 && u < u0 + width && (period <= 0.0 || fract(v / period) < 0.5)
                    }
                    Some(Marking::Zebra { u0, phase }) => {
                        u >= u0 && u < u0 + 4.0 && fract(v + phase) < 0.5
                    }
                    _ => false,
                };
                if marked {
                    a = 0.8 * (1.0 + 0.2 * g);
                    t = 3;
                }
                (a, t)
            }
            Surface::LowerPavement => (
                pavement(
                    c.pavement,
                    c.pavement_albedo * 0.92,
                    u,
                    v,
                    lk.seed ^ 1,
                    fade,
                ),
                0,
            ),
            Surface::Concrete => {
                let g = noise(ffloor(u * 80.0), ffloor(v * 80.0), lk.seed ^ 0xcc) - 0.5;
                let ju = fract(u / 1.5) < 0.01;
                let jv = fract(v / 1.5) < 0.01;
                let mut a = 0.62 * (1.0 + fade * 0.1 * g);
                if ju || jv {
                    a *= 1.0 - 0.4 * fade;
                }
                (a, 4)
            }
            _ => (
                pavement(c.pavement, c.pavement_albedo, u, v, lk.seed, fade),
                0,
            ),
        };
        if lk.leaves > 0.0 {
            let (li, lj) = (ffloor(u * 14.0), ffloor(v * 14.0));
            if noise(li, lj, lk.seed ^ 0x1eaf) < lk.leaves {
                albedo = 0.22 + 0.3 * noise(li, lj, lk.seed ^ 0x0a5a);
                tint = 8;
            }
        }
        if matches!(hit.surface, Surface::Pavement | Surface::CurbTop)
            && let Some((_, nir)) = litter_at(s, p)
        {
            // Vegetation and litter: dark in the visible whatever their NIR brightness.
            albedo = 0.15 + 0.5 * (nir - 0.4);
            tint = 8;
        }
        let mut light = lk.ground + lamp;
        if let Some((a, cc, k)) = s.shadow
            && a[0] * p[0] + a[1] * p[1] > cc
        {
            light = lk.ground * k + lamp;
        }
        let mut l = albedo * light;
        if lk.wet {
            // Darker wet surface plus a sheen that grows toward grazing view angles; puddles mirror more.
            let g = 1.0 + r[2];
            let g2 = g * g;
            let mut spec = 0.35 * g2 * g2 * g;
            if noise(ffloor(u * 1.6), ffloor(v * 1.6), lk.seed ^ 0xbeef) < 0.15 {
                spec *= 2.5;
                l *= 0.6;
            }
            l = l * 0.62 + spec * (lk.sky + lamp * 0.3);
        }
        return (l * lk.gain, tint);
    }
    let vert = lk.vertical + lamp;
    let (albedo, tint) = match hit.surface {
        Surface::Wall => match s.wall {
            Some(w) => {
                let along = -w.n[1] * p[0] + w.n[0] * p[1] + w.v0;
                if w.brick {
                    let rz = p[2] * (1.0 / 0.075);
                    let row = ffloor(rz);
                    let b = along * (1.0 / 0.24) + 0.5 * (row & 1) as f32;
                    let bi = ffloor(b);
                    if rz - (row as f32) < 0.13 || b - (bi as f32) < 0.05 {
                        (0.7, 6u8)
                    } else {
                        (
                            w.albedo * (0.75 + 0.5 * noise(bi, row, lk.seed ^ 0xb1)),
                            5u8,
                        )
                    }
                } else {
                    let g = noise(ffloor(along * 60.0), ffloor(p[2] * 60.0), lk.seed) - 0.5;
                    let base = if p[2] < 0.12 { 0.6 } else { 1.0 };
                    (w.albedo * base * (1.0 + 0.1 * g), 6u8)
                }
            }
            None => (0.5, 6u8),
        },
        Surface::Car => {
            let ob = s.obstacles.get(hit.obstacle as usize);
            let (z0, z1, a) = ob.map_or((0.0, 1.5, 0.5), |o| (o.z0, o.z1, o.albedo));
            let zr = (p[2] - z0) / (z1 - z0).max(0.1);
            if zr < 0.22 {
                (0.05, 1)
            } else if zr > 0.62 {
                (0.1 + 0.25 * lk.sky, 9)
            } else {
                (a * (0.7 + 0.3 * hit.cos_inc), 9)
            }
        }
        Surface::Pole => {
            let a = s
                .obstacles
                .get(hit.obstacle as usize)
                .map_or(0.4, |o| o.albedo);
            (a * (0.5 + 0.6 * hit.cos_inc), 1)
        }
        Surface::Pedestrian => {
            let ob = s.obstacles.get(hit.obstacle as usize);
            let (z1, a) = ob.map_or((1.7, 0.4), |o| (o.z1, o.albedo));
            if p[2] < 0.85 {
                (0.12 * (0.6 + 0.4 * hit.cos_inc), 9)
            } else if p[2] > z1 - 0.25 {
                (0.45, 0)
            } else {
                (a * (0.6 + 0.4 * hit.cos_inc), 9)
            }
        }
        _ => {
            // Sky, or the far background below it (facades, distant ground haze).
            if r[2] > 0.2 {
                return ((0.95 * lk.sky).min(1.0) * lk.gain, 7);
            }
            let col = ffloor(r[1] / r[0].abs().max(0.1) * 12.0);
            let f = 0.3 + 0.3 * noise(col, 7, lk.seed ^ 0xfa);
            return (f * lk.sky * lk.gain, 10);
        }
    };
    (albedo * vert * lk.gain, tint)
}
