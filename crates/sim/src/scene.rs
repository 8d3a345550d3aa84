//! The scene model: seeded walks (sessions) made of scene segments, and the per-frame scene in
//! the walker's frame that both sensors see.
//!
//! Walker frame: origin on the pavement below the sensor head, x forward (walking direction),
//! y to the left, z up, metres. The pavement the walker stands on is the plane z = 0.
//!
//! Determinism: a walk's layout comes from a ChaCha stream keyed by (seed, session index), a
//! frame's own randomness (jitter, noise, blur) from one keyed by (seed, frame index), so a frame
//! is the same whatever the thread count or the order frames are made in.
use curb_data::Label;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::SimConfig;
use crate::variety::Litter;

/// NIR reflectivity of wet ground relative to dry in the fixed model.
pub const DRY_TO_WET: f32 = 0.5;

/// What a scene segment shows; decides the label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SceneKind {
    /// A road curb ahead within the positive distance range and approach angle (positive).
    Approach,
    /// Walking along the pavement with the curb to the side (approach angle ≥ 60°).
    Side,
    /// Open pavement, no curb in sight.
    Open,
    /// A wall ahead.
    Wall,
    /// A step down to more pavement ahead (looks like a curb to a range sensor).
    StepDown,
    /// A driveway ahead: a concrete band at pavement level, pavement again beyond.
    Driveway,
    /// A road curb ahead but farther than the positive range (+1 m margin).
    Far,
}

impl SceneKind {
    /// Every kind, negatives after the positive, in the order of `negative_weights`.
    pub const NEGATIVES: [SceneKind; 6] = [
        SceneKind::Side,
        SceneKind::Open,
        SceneKind::Wall,
        SceneKind::StepDown,
        SceneKind::Driveway,
        SceneKind::Far,
    ];

    /// The tag spelling (`scene` column).
    pub fn as_str(self) -> &'static str {
        match self {
            SceneKind::Approach => "approach",
            SceneKind::Side => "side",
            SceneKind::Open => "open",
            SceneKind::Wall => "wall",
            SceneKind::StepDown => "stepdown",
            SceneKind::Driveway => "driveway",
            SceneKind::Far => "far",
        }
    }

    /// The frame label this scene gets.
    pub fn label(self) -> Label {
        if self == SceneKind::Approach {
            Label::Positive
        } else {
            Label::Negative
        }
    }
}

/// Lighting of a walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Light {
    /// Daylight, sun shadows possible.
    Day,
    /// Dusk: dim, low contrast.
    Dusk,
    /// Night: street light plus the walker's lamp.
    Night,
}

impl Light {
    /// The tag spelling (`light` column).
    pub fn as_str(self) -> &'static str {
        match self {
            Light::Day => "day",
            Light::Dusk => "dusk",
            Light::Night => "night",
        }
    }
}

/// Pavement surface of a walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pavement {
    /// Square slabs of the given edge length, metres.
    Slabs(f32),
    /// A mosaic of small cobbles of the given size, metres.
    Cobbles(f32),
}

impl Pavement {
    /// The tag spelling (`surface` column).
    pub fn as_str(self) -> &'static str {
        match self {
            Pavement::Slabs(_) => "slabs",
            Pavement::Cobbles(_) => "cobbles",
        }
    }
}

/// The surface beyond an edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Beyond {
    /// Asphalt road below a curb.
    Road,
    /// More pavement below a step.
    LowerPavement,
    /// A concrete driveway band at pavement level.
    Concrete,
}

/// What a ray (camera pixel or Leddar beam) hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// The pavement the walker is on (z = 0).
    Pavement,
    /// The top of the curb stone (z = 0).
    CurbTop,
    /// The road below the curb (z = −height).
    Road,
    /// A road marking.
    Marking,
    /// Pavement below a step-down (z = −height).
    LowerPavement,
    /// A driveway's concrete (z = 0).
    Concrete,
    /// A wall.
    Wall,
    /// A parked car.
    Car,
    /// A pole.
    Pole,
    /// A pedestrian.
    Pedestrian,
    /// Nothing within range (sky, far background).
    Sky,
}

impl Surface {
    /// True for ground surfaces (points of the ground profile); false for walls, obstacles, sky.
    pub fn is_ground(self) -> bool {
        matches!(
            self,
            Surface::Pavement
                | Surface::CurbTop
                | Surface::Road
                | Surface::Marking
                | Surface::LowerPavement
                | Surface::Concrete
        )
    }
}

/// A straight edge on the ground: pavement where `n·p < d`, the `beyond` surface where `n·p ≥ d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Unit normal in the ground plane, pointing away from the walker's side.
    pub n: [f32; 2],
    /// Perpendicular distance of the edge line from the walker origin, metres.
    pub d: f32,
    /// Drop beyond the edge, metres (≥ 0; the face below the edge is hidden from the walker).
    pub drop_m: f32,
    /// Surface beyond the edge.
    pub beyond: Beyond,
    /// Width of the curb stone on the pavement side of the edge, metres (0 = none).
    pub curb_width_m: f32,
    /// Width of the beyond band, metres (driveways; pavement again past it). `f32::INFINITY` = no end.
    pub band_m: f32,
    /// Road marking, if any.
    pub marking: Marking,
}

/// Road markings beyond a curb, in edge coordinates (u across, v along the edge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Marking {
    /// No marking.
    None,
    /// A lane line at distance `u0` past the edge, `width` wide, dashed with period `period` (0 = solid).
    Line {
        /// Distance of the line's near side past the edge, metres.
        u0: f32,
        /// Line width, metres.
        width: f32,
        /// Dash period, metres (0 = solid).
        period: f32,
    },
    /// A zebra crossing starting `u0` past the edge, stripes 0.5 m wide and 0.5 m apart along v.
    Zebra {
        /// Distance of the crossing's near side past the edge, metres.
        u0: f32,
        /// Phase of the stripes along the edge, metres.
        phase: f32,
    },
}

/// A vertical wall plane `n·p = d` (the walker on the `n·p < d` side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// Unit normal, pointing away from the walker.
    pub n: [f32; 2],
    /// Distance of the plane from the walker origin, metres.
    pub d: f32,
    /// Texture offset along the wall, metres.
    pub v0: f32,
    /// Height of the wall top, metres.
    pub height_m: f32,
    /// Brick (true) or plaster.
    pub brick: bool,
    /// Base albedo.
    pub albedo: f32,
}

/// The shape of an obstacle in the ground plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A vertical cylinder.
    Cylinder {
        /// Centre, metres.
        c: [f32; 2],
        /// Radius, metres.
        r: f32,
    },
    /// A box aligned with the axes `t` (along) and `n` (across).
    Box {
        /// Centre, metres.
        c: [f32; 2],
        /// Unit axis along the box's length.
        t: [f32; 2],
        /// Half length along `t`, metres.
        half_t: f32,
        /// Half width across, metres.
        half_n: f32,
    },
}

/// An obstacle: a shape extruded from `z0` to `z1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Footprint.
    pub shape: Shape,
    /// Bottom, metres.
    pub z0: f32,
    /// Top, metres.
    pub z1: f32,
    /// What it is (Car, Pole or Pedestrian).
    pub surface: Surface,
    /// Base albedo.
    pub albedo: f32,
}

/// Conditions of a whole walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// Lighting.
    pub light: Light,
    /// Wet ground (rain).
    pub wet: bool,
    /// Share of the ground covered by leaves (0 = none).
    pub leaves: f32,
    /// Pavement kind.
    pub pavement: Pavement,
    /// Pavement albedo.
    pub pavement_albedo: f32,
    /// Road (asphalt) albedo.
    pub road_albedo: f32,
    /// Curb stone albedo.
    pub curb_albedo: f32,
    /// Texture hash seed.
    pub tex_seed: u32,
}

/// The scene of one frame in the walker frame, plus the walker pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// What the segment shows.
    pub kind: SceneKind,
    /// Conditions of the walk.
    pub cond: Conditions,
    /// Ground edge (curb, step, driveway), if any.
    pub edge: Option<Edge>,
    /// Texture frame: ground texture coordinates are `u = tex_n·p + tex_u`, `v = tex_t·p + tex_v`
    /// (anchored to the world, so textures move with the walk).
    pub tex_n: [f32; 2],
    /// See `tex_n`.
    pub tex_u: f32,
    /// See `tex_n`.
    pub tex_v: f32,
    /// A wall, if any.
    pub wall: Option<Wall>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Cast shadow: shadowed where `a·p > c` on the ground (a, c, darkening factor).
    pub shadow: Option<([f32; 2], f32, f32)>,
    /// Vertical offset of the sensor head from its nominal height, metres.
    pub bounce_m: f32,
    /// Pitch of the walker (positive = nose down), degrees.
    pub pitch_deg: f32,
    /// Roll of the walker, degrees.
    pub roll_deg: f32,
    /// Vertical motion blur length, pixels (0 = sharp).
    pub blur_px: u32,
    /// Obstacle tag (`none`, `car`, `pole`, `pedestrian`, `wall`).
    pub obstacle_tag: &'static str,
    /// Vegetation and litter on the pavement (none unless domain variety is on).
    pub litter: Litter,
    /// NIR reflectivity of wet ground relative to dry (0.5 unless domain variety is on).
    pub wet_reflectivity: f32,
}

/// Where a frame sits in the walks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FramePlace {
    /// Session (walk) index.
    pub session: u64,
    /// Frame index within the walk.
    pub frame_in_session: u32,
}

/// Which walk and which frame of it a global frame index is.
pub fn place(cfg: &SimConfig, index: u64) -> FramePlace {
    let per = u64::from(cfg.frames_per_session.max(1));
    FramePlace {
        session: index / per,
        frame_in_session: (index % per) as u32,
    }
}

const SESSION_DOMAIN: u64 = 0x5e55_1011_c0ff_ee01;
const FRAME_DOMAIN: u64 = 0xf4a3_e5ee_d000_0002;

/// The RNG of one walk: ChaCha8 keyed by (seed, session).
pub fn session_rng(seed: u64, session: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed ^ SESSION_DOMAIN);
    r.set_stream(session);
    r
}

/// The RNG of one frame: ChaCha8 keyed by (seed, frame index).
pub fn frame_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed ^ FRAME_DOMAIN);
    r.set_stream(index);
    r
}

fn uni(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f32 {
    if hi > lo {
        rng.random_range(lo..hi) as f32
    } else {
        lo as f32
    }
}

fn chance(rng: &mut ChaCha8Rng, p: f64) -> bool {
    rng.random::<f64>() < p
}

fn rot(v: [f32; 2], a: f32) -> [f32; 2] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// One scene segment of a walk, in the segment's world frame (walker starts at the origin
/// heading +x and moves `step_m` along x per frame).
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    start: u32,
    len: u32,
    kind: SceneKind,
    step_m: f32,
    edge: Option<Edge>,
    wall: Option<Wall>,
    obstacles: Vec<Obstacle>,
    obstacle_tag: &'static str,
    shadow: Option<([f32; 2], f32, f32)>,
    tex_v0: f32,
}

/// The drawn layout of a walk up to (and including) a given frame.
struct Walk {
    cond: Conditions,
    segment: Segment,
}

fn draw_conditions(cfg: &SimConfig, rng: &mut ChaCha8Rng) -> Conditions {
    let s = &cfg.scene;
    let l = rng.random::<f64>();
    let light = if l < s.night_fraction {
        Light::Night
    } else if l < s.night_fraction + s.dusk_fraction {
        Light::Dusk
    } else {
        Light::Day
    };
    let wet = chance(rng, s.wet_fraction);
    let leaves = if chance(rng, s.leaves_fraction) {
        uni(rng, 0.05, 0.35)
    } else {
        0.0
    };
    let pavement = if chance(rng, s.cobble_fraction) {
        Pavement::Cobbles(uni(rng, 0.08, 0.13))
    } else {
        Pavement::Slabs(uni(rng, 0.3, 0.6))
    };
    Conditions {
        light,
        wet,
        leaves,
        pavement,
        pavement_albedo: uni(rng, 0.45, 0.68),
        road_albedo: uni(rng, 0.16, 0.30),
        curb_albedo: uni(rng, 0.58, 0.80),
        tex_seed: rng.random::<u32>(),
    }
}

/// Along-walk start distance and per-frame step of an approach-like segment, and its length.
fn walk_in(rng: &mut ChaCha8Rng, cfg: &SimConfig, lo: f64, hi: f64) -> (f32, f32, u32) {
    let s = &cfg.scene;
    let speed = uni(rng, s.walk_speed_mps[0], s.walk_speed_mps[1]);
    let step = (speed * cfg.frame_interval_ms as f32 / 1000.0).max(1e-3);
    let start = uni(rng, (hi - 0.8).max(lo), hi);
    let len = (((start - lo as f32) / step).floor() as u32).saturating_add(1);
    (start, step, len.clamp(1, 400))
}

fn draw_marking(rng: &mut ChaCha8Rng) -> Marking {
    let m = rng.random::<f64>();
    if m < 0.35 {
        Marking::None
    } else if m < 0.75 {
        Marking::Line {
            u0: uni(rng, 0.3, 1.2),
            width: uni(rng, 0.10, 0.15),
            period: if chance(rng, 0.5) {
                uni(rng, 2.0, 6.0)
            } else {
                0.0
            },
        }
    } else {
        Marking::Zebra {
            u0: uni(rng, 0.4, 1.0),
            phase: uni(rng, 0.0, 1.0),
        }
    }
}

fn curb_height(rng: &mut ChaCha8Rng, cfg: &SimConfig) -> f32 {
    let s = &cfg.scene;
    if chance(rng, s.lowered_kerb_fraction) {
        let hi = s.curb_height_m[1].min(0.05);
        let lo = s.curb_height_m[0].min(hi);
        uni(rng, lo, hi)
    } else {
        let lo = s.curb_height_m[0].max(0.06).min(s.curb_height_m[1]);
        uni(rng, lo, s.curb_height_m[1])
    }
}

/// Half width of the corridor a walker and its user sweep (centre line to either side), metres.
pub const WALKER_HALF_WIDTH_M: f32 = 0.5;
/// How far ahead of a segment's last position the walker keeps clear of obstacles, metres.
pub const WALKER_STOP_M: f32 = 0.8;
/// Draws of a pole's or pedestrian's place before the segment goes without one.
const OBSTACLE_TRIES: usize = 8;

/// True when a cylinder at `c` (segment frame, metres) of radius `r` stands where the walker
/// goes: within `WALKER_HALF_WIDTH_M` of the path from x = 0 to `end_x + WALKER_STOP_M`.
pub fn in_walkers_way(c: [f32; 2], r: f32, end_x: f32) -> bool {
    c[0] + r > 0.0 && c[0] - r < end_x + WALKER_STOP_M && c[1].abs() < r + WALKER_HALF_WIDTH_M
}

/// Draw one segment; `positive` picks the approach scene.
fn draw_segment(
    cfg: &SimConfig,
    cond: &Conditions,
    rng: &mut ChaCha8Rng,
    start: u32,
    positive: bool,
) -> Segment {
    let s = &cfg.scene;
    let [plo, phi] = s.positive_distance_m;
    let kind = if positive {
        SceneKind::Approach
    } else {
        let w = s.negative_weights.as_array();
        let total: f64 = w.iter().sum();
        let mut x = rng.random::<f64>() * total;
        let mut k = SceneKind::Open;
        for (i, wi) in w.iter().enumerate() {
            if x < *wi {
                k = SceneKind::NEGATIVES[i];
                break;
            }
            x -= wi;
        }
        k
    };
    let yaw_margin = s.yaw_jitter_deg;
    let max_ang = (s.approach_max_deg - yaw_margin).max(0.0).to_radians();
    let ahead_angle = |rng: &mut ChaCha8Rng| uni(rng, -max_ang, max_ang);
    let mut edge = None;
    let mut wall = None;
    let (mut step, mut len);
    match kind {
        SceneKind::Approach | SceneKind::Far | SceneKind::StepDown | SceneKind::Driveway => {
            let (lo, hi) = if kind == SceneKind::Far {
                (phi + 1.0, phi + 4.0)
            } else {
                (plo, phi)
            };
            let (d0, st, ln) = walk_in(rng, cfg, lo, hi);
            step = st;
            len = ln;
            let th = ahead_angle(rng);
            let n = [th.cos(), th.sin()];
            let (beyond, drop_m, curb_w, band) = match kind {
                SceneKind::StepDown => (
                    Beyond::LowerPavement,
                    uni(rng, 0.06, 0.2),
                    0.0,
                    f32::INFINITY,
                ),
                SceneKind::Driveway => (Beyond::Concrete, 0.0, 0.0, uni(rng, 2.5, 4.0)),
                _ => (
                    Beyond::Road,
                    curb_height(rng, cfg),
                    uni(rng, 0.12, 0.3),
                    f32::INFINITY,
                ),
            };
            let marking = if beyond == Beyond::Road {
                draw_marking(rng)
            } else {
                Marking::None
            };
            edge = Some(Edge {
                n,
                d: d0 * n[0],
                drop_m,
                beyond,
                curb_width_m: curb_w,
                band_m: band,
                marking,
            });
        }
        SceneKind::Side => {
            let (_, st, ln) = walk_in(rng, cfg, plo, phi);
            step = st;
            len = ln;
            let th = uni(rng, 60f64.to_radians(), 120f64.to_radians());
            let sign = if chance(rng, 0.5) { 1.0 } else { -1.0 };
            let n = [th.cos(), sign * th.sin()];
            let mut d = uni(rng, 0.3, 2.5);
            if n[0] > 0.0 {
                // Keep the crossing point ahead beyond 0.6 m for the whole segment.
                d = d.max((0.6 + len as f32 * step) * n[0]);
            }
            edge = Some(Edge {
                n,
                d,
                drop_m: curb_height(rng, cfg),
                beyond: Beyond::Road,
                curb_width_m: uni(rng, 0.12, 0.3),
                band_m: f32::INFINITY,
                marking: draw_marking(rng),
            });
        }
        SceneKind::Open => {
            let (_, st, ln) = walk_in(rng, cfg, plo, phi);
            step = st;
            len = ln;
        }
        SceneKind::Wall => {
            let (d0, st, ln) = walk_in(rng, cfg, 0.6, 3.5);
            step = st;
            len = ln;
            let th = uni(rng, -0.5, 0.5);
            let n = [th.cos(), th.sin()];
            wall = Some(Wall {
                n,
                d: d0 * n[0],
                v0: uni(rng, 0.0, 10.0),
                height_m: uni(rng, 2.0, 4.0),
                brick: chance(rng, 0.5),
                albedo: uni(rng, 0.3, 0.75),
            });
        }
    }
    if step <= 0.0 {
        step = 0.05;
    }
    len = len.max(1);
    // Obstacles, in the segment's world frame.
    let mut obstacles = Vec::new();
    let mut obstacle_tag = if wall.is_some() { "wall" } else { "none" };
    if chance(rng, s.obstacle_fraction) {
        let on_road = edge.is_some_and(|e| e.beyond == Beyond::Road);
        let pick = rng.random::<f64>();
        let push_to_pavement = |p: [f32; 2]| -> [f32; 2] {
            match edge {
                Some(e) => {
                    let u = dot(e.n, p) - e.d;
                    if u > -0.35 {
                        let shift = u + 0.35;
                        [p[0] - e.n[0] * shift, p[1] - e.n[1] * shift]
                    } else {
                        p
                    }
                }
                None => p,
            }
        };
        if on_road && pick < 0.4 {
            if let Some(e) = edge {
                let t = [-e.n[1], e.n[0]];
                let u_c = e.d + uni(rng, 0.25, 0.7) + 0.9;
                let v_c = uni(rng, -4.0, 4.0);
                let c = [e.n[0] * u_c + t[0] * v_c, e.n[1] * u_c + t[1] * v_c];
                obstacles.push(Obstacle {
                    shape: Shape::Box {
                        c,
                        t,
                        half_t: uni(rng, 2.0, 2.5),
                        half_n: 0.9,
                    },
                    z0: -e.drop_m,
                    z1: -e.drop_m + uni(rng, 1.4, 1.8),
                    surface: Surface::Car,
                    albedo: uni(rng, 0.08, 0.85),
                });
                obstacle_tag = "car";
            }
        } else {
            let pole = pick < 0.7;
            let (x, y, r) = if pole {
                ([1.0, 4.5], [-1.6, 1.6], [0.04, 0.09])
            } else {
                ([1.5, 6.0], [-2.2, 2.2], [0.17, 0.25])
            };
            let end_x = (len - 1) as f32 * step;
            // A walker steers round what stands in its way: redraw until clear of the path.
            let spot = (0..OBSTACLE_TRIES).find_map(|_| {
                let c = push_to_pavement([uni(rng, x[0], x[1]), uni(rng, y[0], y[1])]);
                let r = uni(rng, r[0], r[1]);
                (!in_walkers_way(c, r, end_x)).then_some((c, r))
            });
            if let Some((c, r)) = spot {
                let (z1, surface, albedo, tag) = if pole {
                    (
                        uni(rng, 2.5, 4.0),
                        Surface::Pole,
                        uni(rng, 0.2, 0.6),
                        "pole",
                    )
                } else {
                    (
                        uni(rng, 1.55, 1.9),
                        Surface::Pedestrian,
                        uni(rng, 0.1, 0.6),
                        "pedestrian",
                    )
                };
                obstacles.push(Obstacle {
                    shape: Shape::Cylinder { c, r },
                    z0: -0.5,
                    z1,
                    surface,
                    albedo,
                });
                obstacle_tag = tag;
            }
        }
    }
    let shadow = if cond.light != Light::Night && chance(rng, s.shadow_fraction) {
        let a = rng.random_range(0.0..std::f32::consts::TAU);
        let an = [a.cos(), a.sin()];
        let c = dot(an, [uni(rng, 0.5, 4.0), uni(rng, -1.5, 1.5)]);
        let k = if cond.light == Light::Day {
            uni(rng, 0.35, 0.6)
        } else {
            uni(rng, 0.7, 0.85)
        };
        Some((an, c, k))
    } else {
        None
    };
    Segment {
        start,
        len,
        kind,
        step_m: step,
        edge,
        wall,
        obstacles,
        obstacle_tag,
        shadow,
        tex_v0: uni(rng, -50.0, 50.0),
    }
}

/// Lay out a walk until the segment holding `frame_in_session`.
fn walk_until(cfg: &SimConfig, seed: u64, session: u64, frame_in_session: u32) -> Walk {
    let mut rng = session_rng(seed, session);
    let cond = draw_conditions(cfg, &mut rng);
    let target = cfg.positive_fraction;
    let mut pos_frames = 0u64;
    let mut start = 0u32;
    let mut first = true;
    loop {
        // Error diffusion keeps each walk close to the target share of positives.
        let positive = if first {
            chance(&mut rng, target)
        } else {
            (pos_frames as f64) < target * f64::from(start)
        };
        first = false;
        let seg = draw_segment(cfg, &cond, &mut rng, start, positive);
        let end = start.saturating_add(seg.len);
        if frame_in_session < end {
            return Walk { cond, segment: seg };
        }
        if positive {
            pos_frames += u64::from(seg.len);
        }
        start = end;
    }
}

/// The scene of global frame `index` (deterministic in `seed` and `index`).
pub fn frame_scene(cfg: &SimConfig, seed: u64, index: u64) -> (Scene, ChaCha8Rng) {
    let pl = place(cfg, index);
    let walk = walk_until(cfg, seed, pl.session, pl.frame_in_session);
    let seg = &walk.segment;
    let j = (pl.frame_in_session - seg.start) as f32;
    let mut rng = frame_rng(seed, index);
    let s = &cfg.scene;
    let jit = |rng: &mut ChaCha8Rng, a: f64| uni(rng, -a, a);
    let bounce = jit(&mut rng, s.height_jitter_m);
    let pitch = jit(&mut rng, s.pitch_jitter_deg);
    let roll = jit(&mut rng, s.roll_jitter_deg);
    let yaw = jit(&mut rng, s.yaw_jitter_deg).to_radians();
    let blur_px = if cfg.camera.max_blur_px > 0 && chance(&mut rng, cfg.camera.blur_probability) {
        rng.random_range(1..=cfg.camera.max_blur_px)
    } else {
        0
    };
    // Walker at w, heading rotated by yaw: walker-frame p = R(-yaw)(world - w).
    let w = [j * seg.step_m, 0.0];
    let to_walker_dir = |v: [f32; 2]| rot(v, -yaw);
    let to_walker_pt = |p: [f32; 2]| rot([p[0] - w[0], p[1] - w[1]], -yaw);
    let edge = seg.edge.map(|e| Edge {
        n: to_walker_dir(e.n),
        d: e.d - dot(e.n, w),
        ..e
    });
    let (tex_n_world, tex_u) = match seg.edge {
        Some(e) => (e.n, dot(e.n, w) - e.d),
        None => ([1.0, 0.0], w[0]),
    };
    let tex_t_world = [-tex_n_world[1], tex_n_world[0]];
    let tex_v = dot(tex_t_world, w) + seg.tex_v0;
    let wall = seg.wall.map(|wl| Wall {
        n: to_walker_dir(wl.n),
        d: wl.d - dot(wl.n, w),
        v0: wl.v0 + dot([-wl.n[1], wl.n[0]], w),
        ..wl
    });
    let obstacles = seg
        .obstacles
        .iter()
        .map(|o| Obstacle {
            shape: match o.shape {
                Shape::Cylinder { c, r } => Shape::Cylinder {
                    c: to_walker_pt(c),
                    r,
                },
                Shape::Box {
                    c,
                    t,
                    half_t,
                    half_n,
                } => Shape::Box {
                    c: to_walker_pt(c),
                    t: to_walker_dir(t),
                    half_t,
                    half_n,
                },
            },
            ..*o
        })
        .collect();
    let shadow = seg
        .shadow
        .map(|(a, c, k)| (to_walker_dir(a), c - dot(a, w), k));
    let scene = Scene {
        kind: seg.kind,
        cond: walk.cond,
        edge,
        tex_n: to_walker_dir(tex_n_world),
        tex_u,
        tex_v,
        wall,
        obstacles,
        shadow,
        bounce_m: bounce,
        pitch_deg: pitch,
        roll_deg: roll,
        blur_px,
        obstacle_tag: seg.obstacle_tag,
        litter: Litter::default(),
        wet_reflectivity: DRY_TO_WET,
    };
    (scene, rng)
}
