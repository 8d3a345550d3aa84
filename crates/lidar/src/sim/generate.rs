//! Seeded random scenes: urban (curbs 0.05–0.20 m, straight, curved or an intersection, parked
//! cars, pedestrians, poles, trees, bushes, buildings), highway (wide road, 0.5–1.0 m
//! barriers, traffic) and residential (an urban street with driveways and kerb ramps, a rough
//! grass verge, garden walls and hedges, more parked cars).
use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::scene::{Lowered, Scene, SceneKind, Shape, Strip, Verge, level};

pub(crate) fn uni(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..b)
}

/// Draw a scene of `kind` from `rng`; the sensor is on the road at the origin, heading +x.
pub fn random_scene(kind: SceneKind, rng: &mut ChaCha8Rng, mount_height_m: f64) -> Scene {
    // A residential street is drawn as an urban one, then gains its own features.
    let urban = kind != SceneKind::Highway;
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
        lowered: Vec::new(),
        verge: None,
    };
    level(&mut sc, mount_height_m);
    if kind == SceneKind::Residential {
        lower_curbs(&mut sc, rng);
        sc.verge = Some(draw_verge(rng));
    }
    place_objects(&mut sc, rng);
    if kind == SceneKind::Residential {
        place_residential(&mut sc, rng);
    }
    sc
}

/// Driveways and kerb ramps along every edge within 45 m: a lowered stretch 2.5–6 m long every
/// 5–20 m of curb, its lip 0–4 cm above the road and its ramp 0.4–1.2 m deep (dropped kerbs:
/// a lip of at most a few centimetres, so that wheels and walkers roll over it).
fn lower_curbs(sc: &mut Scene, rng: &mut ChaCha8Rng) {
    let ext = 45.0;
    let mut lowered = Vec::new();
    for (i, s) in sc.strips.iter().enumerate() {
        for edge in s.edges(ext, 0.25) {
            let inside: Vec<[f64; 2]> = edge
                .into_iter()
                .filter(|p| p[0].abs() <= ext && p[1].abs() <= ext)
                .collect();
            let mut next = uni(rng, 0.0, 15.0);
            let mut walked = 0.0;
            for w in inside.windows(2) {
                walked += ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
                if walked < next {
                    continue;
                }
                let len = uni(rng, 2.5, 6.0);
                let (side, t0) = s.along(w[1][0], w[1][1]);
                lowered.push(Lowered {
                    strip: i,
                    side,
                    from_m: t0,
                    to_m: t0 + len,
                    lip_m: uni(rng, 0.0, 0.04),
                    ramp_m: uni(rng, 0.4, 1.2),
                });
                next = walked + len + uni(rng, 5.0, 20.0);
            }
        }
    }
    sc.lowered = lowered;
}

/// A grass verge 0.8–2.5 m wide from 0.2–0.4 m behind the curb (the curb stone), its mean level
/// 3 cm below to 2 cm above the sidewalk, with bumps of 0.5–2 cm over 0.4–2 m (tufts, ruts).
fn draw_verge(rng: &mut ChaCha8Rng) -> Verge {
    let from_m = uni(rng, 0.2, 0.4);
    let to_m = from_m + uni(rng, 0.8, 2.5);
    let bumps = (0..3)
        .map(|_| {
            let lam = uni(rng, 0.4, 2.0);
            let dir = uni(rng, 0.0, TAU);
            [
                uni(rng, 0.005, 0.02),
                TAU / lam * dir.cos(),
                TAU / lam * dir.sin(),
                uni(rng, 0.0, TAU),
            ]
        })
        .collect();
    Verge {
        from_m,
        to_m,
        offset_m: uni(rng, -0.03, 0.02),
        bumps,
    }
}

/// What a residential street adds to an urban one's objects: garden walls (0.3–1.2 m) and
/// hedges (0.8–1.8 m, 0.6–1.0 m thick) in runs along the property line 2.5–5 m behind the curb,
/// open at driveways, and 2–7 more cars parked along the curb.
fn place_residential(sc: &mut Scene, rng: &mut ChaCha8Rng) {
    let frames = edge_frames(sc, 45.0, 2.0);
    let line = uni(rng, 2.5, 5.0);
    let mut obj = Vec::new();
    let mut run = 0usize;
    let mut kind = (0.2, 0.8);
    for &(p, t, n) in &frames {
        if run == 0 {
            // A new run of 3–10 pieces of 2 m, or (3 times in 10) a gap of one piece.
            let hedge = rng.random_bool(0.4);
            kind = if hedge {
                (uni(rng, 0.3, 0.5), uni(rng, 0.8, 1.8))
            } else {
                (0.12, uni(rng, 0.3, 1.2))
            };
            run = if rng.random_bool(0.7) {
                rng.random_range(3..11)
            } else {
                0
            };
            if run == 0 {
                continue;
            }
        }
        run -= 1;
        if sc.is_lowered(p[0], p[1]) {
            continue;
        }
        let c = [p[0] + n[0] * (line + kind.0), p[1] + n[1] * (line + kind.0)];
        if sc.road_dist(c[0], c[1]).0 < line - 0.5 {
            continue;
        }
        let z = sc.ground(c[0], c[1]).0;
        obj.push(Shape::Box {
            c,
            yaw: t[1].atan2(t[0]),
            h: [1.0, kind.0],
            z0: z - 0.3,
            z1: z + kind.1,
        });
    }
    let cars = edge_frames(sc, 45.0, 1.0);
    if !cars.is_empty() {
        for _ in 0..rng.random_range(2..8) {
            let frame = cars[rng.random_range(0..cars.len())];
            let off = uni(rng, 1.0, 1.3);
            obj.extend(parked_car(sc, frame, off, rng));
        }
    }
    sc.objects.extend(obj);
}

/// A car parked on the road `off` metres from the edge at `frame` (a point on the edge, its
/// tangent and its off-road normal), 4.5 × 1.8 m and 1.4–1.7 m high; none where it would stand
/// on the vehicle.
fn parked_car(
    sc: &Scene,
    (p, t, n): ([f64; 2], [f64; 2], [f64; 2]),
    off: f64,
    rng: &mut ChaCha8Rng,
) -> Option<Shape> {
    let c = [p[0] - n[0] * off, p[1] - n[1] * off];
    if c[0].abs() < 4.0 && c[1].abs() < 3.0 {
        return None;
    }
    let z = sc.ground(c[0], c[1]).0;
    Some(Shape::Box {
        c,
        yaw: t[1].atan2(t[0]),
        h: [2.25, 0.9],
        z0: z + 0.18,
        z1: z + uni(rng, 1.4, 1.7),
    })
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
    let urban = sc.kind != SceneKind::Highway;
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
                let frame = pick(rng);
                obj.extend(parked_car(sc, frame, 1.1, rng));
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
