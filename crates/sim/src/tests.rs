//! Unit tests of the physics, renderer, determinism and the dataset writer.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use curb_data::{Label, N_CHANNELS};

use crate::leddar::simulate_leddar;
use crate::scene::{
    Beyond, Conditions, Edge, Light, Marking, Pavement, Scene, SceneKind, Shape, Surface,
    WALKER_HALF_WIDTH_M, Wall, frame_rng, frame_scene,
};
use crate::trace::trace;
use crate::{Scratch, SimConfig, Simulator, simulate, simulate_frame};

fn cond() -> Conditions {
    Conditions {
        light: Light::Day,
        wet: false,
        leaves: 0.0,
        pavement: Pavement::Slabs(0.4),
        pavement_albedo: 0.55,
        road_albedo: 0.25,
        curb_albedo: 0.7,
        tex_seed: 1,
    }
}

fn flat_scene() -> Scene {
    Scene {
        kind: SceneKind::Open,
        cond: cond(),
        edge: None,
        tex_n: [1.0, 0.0],
        tex_u: 0.0,
        tex_v: 0.0,
        wall: None,
        obstacles: Vec::new(),
        shadow: None,
        bounce_m: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        blur_px: 0,
        obstacle_tag: "none",
        litter: crate::variety::Litter::default(),
        wet_reflectivity: crate::scene::DRY_TO_WET,
    }
}

fn curb_scene(d: f32, drop: f32) -> Scene {
    Scene {
        kind: SceneKind::Approach,
        edge: Some(Edge {
            n: [1.0, 0.0],
            d,
            drop_m: drop,
            beyond: Beyond::Road,
            curb_width_m: 0.15,
            band_m: f32::INFINITY,
            marking: Marking::None,
        }),
        tex_u: -d,
        ..flat_scene()
    }
}

/// A steep 30°–60° fan (2° apart), the geometry the edge-geometry tests below are worked out for.
fn steep_fan(cfg: &mut SimConfig) {
    cfg.leddar.channel_depression_deg = (0..N_CHANNELS).map(|i| 30.0 + 2.0 * i as f64).collect();
}

/// A Leddar model with no noise, dropouts or spurious returns.
fn clean_cfg() -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.leddar.range_noise_m = 0.0;
    cfg.leddar.range_noise_per_m = 0.0;
    cfg.leddar.dropout_probability = 0.0;
    cfg.leddar.spurious_probability = 0.0;
    cfg.leddar.amplitude_threshold = 0.0;
    cfg
}

fn angles(cfg: &SimConfig) -> Vec<f32> {
    cfg.leddar
        .channel_depression_deg
        .iter()
        .map(|a| (*a as f32).to_radians())
        .collect()
}

#[test]
fn flat_pavement_ranges_are_h_over_sin() {
    let cfg = clean_cfg();
    let h = cfg.leddar.mount_height_m as f32;
    let (r, t) = simulate_leddar(&cfg.leddar, &flat_scene(), &mut frame_rng(1, 0));
    for (i, a) in angles(&cfg).iter().enumerate() {
        let want = h / a.sin();
        let got = r.distances[i].unwrap();
        assert!((got - want).abs() < 1e-4, "ch{i}: {got} vs {want}");
        assert_eq!(t.surface[i], Surface::Pavement);
        assert!(r.amplitudes[i] > 0.0);
    }
    // With the default noise the mean error over many frames stays within the noise.
    let cfg = SimConfig::default();
    let mut sum = [0.0f64; N_CHANNELS];
    let mut n = [0u32; N_CHANNELS];
    for k in 0..300 {
        let (r, t) = simulate_leddar(&cfg.leddar, &flat_scene(), &mut frame_rng(2, k));
        for i in 0..N_CHANNELS {
            if let (Some(d), false) = (r.distances[i], t.spurious[i]) {
                sum[i] += f64::from(d - t.true_range_m[i]);
                n[i] += 1;
                assert!((d - t.true_range_m[i]).abs() < 0.15, "noise too large: {d}");
            }
        }
    }
    for i in 0..N_CHANNELS {
        assert!(n[i] > 250, "ch{i}: only {} echoes", n[i]);
        assert!((sum[i] / f64::from(n[i])).abs() < 0.005, "ch{i} biased");
    }
}

#[test]
fn curb_drop_lengthens_far_channels_by_drop_over_sin() {
    let mut cfg = clean_cfg();
    steep_fan(&mut cfg);
    let h = cfg.leddar.mount_height_m as f32;
    let (d, drop) = (1.0f32, 0.15f32);
    let (flat, _) = simulate_leddar(&cfg.leddar, &flat_scene(), &mut frame_rng(1, 0));
    let (curb, truth) = simulate_leddar(&cfg.leddar, &curb_scene(d, drop), &mut frame_rng(1, 0));
    let mut longer = 0;
    for (i, a) in angles(&cfg).iter().enumerate() {
        let x_flat = h / a.tan();
        let (f, c) = (flat.distances[i].unwrap(), curb.distances[i].unwrap());
        if x_flat >= d {
            longer += 1;
            assert!((c - f - drop / a.sin()).abs() < 1e-4, "ch{i}: {c} - {f}");
            assert_eq!(truth.surface[i], Surface::Road);
        } else {
            assert!(
                (c - f).abs() < 1e-5,
                "ch{i} near the walker must not change"
            );
        }
    }
    // 0.9 m mount: channels shallower than atan(0.9/1.0) ≈ 42° (30°..40°) pass the edge.
    assert_eq!(longer, 6);
}

#[test]
fn curb_face_is_hidden() {
    let (d, drop, h) = (1.2f32, 0.2f32, 0.9f32);
    let s = curb_scene(d, drop);
    for k in 0..2000 {
        let a = (20.0 + 40.0 * k as f32 / 2000.0).to_radians();
        let hit = trace(&s, [0.0, 0.0, h], [a.cos(), 0.0, -a.sin()]);
        let z = hit.p[2];
        assert!(
            z == 0.0 || (z + drop).abs() < 1e-6,
            "hit at z={z} (the face)"
        );
        if z < 0.0 {
            assert!(hit.p[0] >= d, "road hit before the edge");
            assert_eq!(hit.surface, Surface::Road);
        } else {
            assert!(hit.p[0] < d + 1e-4);
        }
    }
}

#[test]
fn wall_hits_are_short_and_outliers() {
    let cfg = clean_cfg();
    let mut s = flat_scene();
    s.kind = SceneKind::Wall;
    s.wall = Some(Wall {
        n: [1.0, 0.0],
        d: 1.0,
        v0: 0.0,
        height_m: 3.0,
        brick: true,
        albedo: 0.5,
    });
    let (r, t) = simulate_leddar(&cfg.leddar, &s, &mut frame_rng(3, 0));
    let mut walls = 0;
    for i in 0..N_CHANNELS {
        if t.surface[i] == Surface::Wall {
            walls += 1;
            let a = t.depression_deg[i].to_radians();
            assert!((r.distances[i].unwrap() - 1.0 / a.cos()).abs() < 1e-4);
        }
    }
    assert!(walls >= 5, "{walls} wall hits");
    let truth = crate::truth_of(&s, t);
    assert_eq!(truth.outlier.iter().filter(|o| **o).count(), walls);
    assert_eq!(truth.wall_distance_m, Some(1.0));
}

#[test]
fn dropouts_are_none_and_spurious_are_flagged() {
    let mut cfg = clean_cfg();
    cfg.leddar.dropout_probability = 1.0;
    let (r, t) = simulate_leddar(&cfg.leddar, &flat_scene(), &mut frame_rng(4, 0));
    assert!(r.distances.iter().all(Option::is_none));
    assert!(t.no_echo.iter().all(|b| *b));
    assert!(r.amplitudes.iter().all(|a| *a == 0.0));

    cfg.leddar.dropout_probability = 0.2;
    let mut none = 0;
    for k in 0..100 {
        let (r, _) = simulate_leddar(&cfg.leddar, &flat_scene(), &mut frame_rng(4, k));
        none += r.distances.iter().filter(|d| d.is_none()).count();
    }
    assert!((200..=450).contains(&none), "{none} no-echo of 1600");

    let mut cfg = clean_cfg();
    cfg.leddar.spurious_probability = 1.0;
    let s = flat_scene();
    let (r, t) = simulate_leddar(&cfg.leddar, &s, &mut frame_rng(5, 0));
    let truth = crate::truth_of(&s, t);
    for i in 0..N_CHANNELS {
        assert!(truth.leddar.spurious[i] && truth.outlier[i]);
        assert!(r.distances[i].unwrap() <= truth.leddar.true_range_m[i]);
    }
}

#[test]
fn dark_wet_asphalt_far_away_loses_echoes_by_amplitude() {
    let mut cfg = clean_cfg();
    steep_fan(&mut cfg);
    cfg.leddar.amplitude_threshold = 30.0;
    let mut s = curb_scene(0.6, 0.2);
    s.cond.wet = true;
    s.cond.road_albedo = 0.15;
    let (r, t) = simulate_leddar(&cfg.leddar, &s, &mut frame_rng(6, 0));
    // The farthest channel (30°) sees wet dark road ≈ 2.2 m away: weak echo.
    assert_eq!(t.surface[0], Surface::Road);
    assert!(r.distances[0].is_none());
    assert!(r.distances[N_CHANNELS - 1].is_some());
}

#[test]
fn same_seed_same_frame_different_seed_different() {
    let cfg = SimConfig::default();
    let a = simulate_frame(&cfg, 11, 37);
    let b = simulate_frame(&cfg, 11, 37);
    let c = simulate_frame(&cfg, 12, 37);
    assert_eq!(a.leddar, b.leddar);
    assert_eq!(a.truth, b.truth);
    let (ia, ib, ic) = (a.image.unwrap(), b.image.unwrap(), c.image.unwrap());
    assert_eq!(ia.as_bytes(), ib.as_bytes());
    assert_ne!(ia.as_bytes(), ic.as_bytes());
    assert_eq!(ia.width(), 225);
    assert_eq!(ia.color(), image::ColorType::L8);
}

#[test]
fn labels_balanced_and_consistent_with_truth() {
    let cfg = SimConfig::default();
    let sim = Simulator::new(cfg.clone()).unwrap();
    let mut sc = Scratch::default();
    let mut px = Vec::new();
    let (mut pos, mut neg) = (0, 0);
    let mut kinds = std::collections::BTreeSet::new();
    for i in 0..3000 {
        let f = sim.frame_parts(5, i, false, &mut sc, &mut px);
        kinds.insert(f.truth.kind.as_str());
        match f.label {
            Label::Positive => {
                pos += 1;
                assert!(f.truth.curb_present);
                let d = f.truth.step_distance_m.unwrap();
                assert!((0.95..=3.1).contains(&d), "positive at {d} m");
                assert!(f.truth.approach_deg.unwrap().abs() <= 40.0 + 1e-3);
                assert!(
                    f.truth.step_height_m >= 0.02 - 1e-6 && f.truth.step_height_m <= 0.2 + 1e-6
                );
            }
            Label::Negative => {
                neg += 1;
                if f.truth.curb_present && f.truth.kind != SceneKind::Far {
                    assert!(f.truth.approach_deg.unwrap().abs() >= 55.0);
                }
                if f.truth.kind == SceneKind::Far {
                    assert!(f.truth.step_distance_m.unwrap() > 3.8);
                }
            }
        }
    }
    let share = pos as f64 / (pos + neg) as f64;
    assert!((0.42..=0.58).contains(&share), "positive share {share}");
    assert_eq!(kinds.len(), 7, "{kinds:?}");
}

#[test]
fn walker_keeps_clear_of_poles_and_pedestrians() {
    let cfg = SimConfig {
        frame_interval_ms: 500,
        ..SimConfig::default()
    };
    let (mut poles, mut pedestrians, mut ahead) = (0, 0, 0);
    let frames = 4000;
    for i in 0..frames {
        let (scene, _) = frame_scene(&cfg, 3, i);
        for o in &scene.obstacles {
            let Shape::Cylinder { c, r } = o.shape else {
                continue;
            };
            // The walker is the origin of its own frame.
            let gap = c[0].hypot(c[1]) - r;
            assert!(
                gap >= WALKER_HALF_WIDTH_M - 1e-4,
                "frame {i}: {:?} {gap:.2} m from the walker",
                o.surface
            );
            match o.surface {
                Surface::Pole => poles += 1,
                Surface::Pedestrian => pedestrians += 1,
                _ => {}
            }
            // Obstacles straight ahead, beyond where the walker stops, are still drawn.
            if c[1].abs() < r + 0.2 && c[0] > 0.0 {
                ahead += 1;
            }
        }
    }
    // Obstacles in 30 % of segments, poles 30 % and pedestrians 30 % of those on the road side.
    assert!(poles > frames / 40, "{poles} pole frames");
    assert!(pedestrians > frames / 40, "{pedestrians} pedestrian frames");
    assert!(
        ahead > frames / 200,
        "{ahead} frames with an obstacle straight ahead"
    );
}

#[test]
fn night_is_darker_and_rgb_has_three_channels() {
    let cfg = SimConfig::default();
    let sim = Simulator::new(cfg).unwrap();
    let mut sc = Scratch::default();
    let mut px = Vec::new();
    let mut day = flat_scene();
    day.cond.light = Light::Day;
    let mut night = day.clone();
    night.cond.light = Light::Night;
    sim.camera()
        .render(&day, &mut frame_rng(1, 0), &mut sc, &mut px);
    let mean_day = px.iter().map(|v| f64::from(*v)).sum::<f64>() / px.len() as f64;
    sim.camera()
        .render(&night, &mut frame_rng(1, 0), &mut sc, &mut px);
    let mean_night = px.iter().map(|v| f64::from(*v)).sum::<f64>() / px.len() as f64;
    assert!(mean_night < 0.6 * mean_day, "{mean_night} vs {mean_day}");
    assert!(mean_day > 60.0, "day image too dark: {mean_day}");

    let mut cfg = SimConfig::default();
    cfg.camera.rgb = true;
    cfg.camera.width = 64;
    cfg.camera.height = 48;
    let f = simulate_frame(&cfg, 1, 0);
    let img = f.image.unwrap();
    assert_eq!((img.width(), img.height()), (64, 48));
    assert_eq!(img.color(), image::ColorType::Rgb8);
}

#[test]
fn camera_sees_the_road_beyond_the_curb() {
    // The bottom of the image is pavement, the top beyond a 1.5 m curb is asphalt: darker.
    let sim = Simulator::new(SimConfig::default()).unwrap();
    let mut sc = Scratch::default();
    let mut px = Vec::new();
    sim.camera().render(
        &curb_scene(1.5, 0.15),
        &mut frame_rng(1, 0),
        &mut sc,
        &mut px,
    );
    let w = sim.camera().width;
    let row_mean = |y: usize| {
        px[y * w..(y + 1) * w]
            .iter()
            .map(|v| f64::from(*v))
            .sum::<f64>()
            / w as f64
    };
    let top = (5..25).map(row_mean).sum::<f64>() / 20.0;
    let bottom = (200..220).map(row_mean).sum::<f64>() / 20.0;
    assert!(top < 0.7 * bottom, "top {top} bottom {bottom}");
}

fn read_all(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn dataset_is_identical_across_thread_counts() {
    let mut cfg = SimConfig::default();
    cfg.camera.width = 48;
    cfg.camera.height = 40;
    cfg.frames_per_session = 10;
    cfg.chunk_frames = 7;
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let run = |dir: &Path, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| simulate(&cfg, dir, 30, 9, &mut |_| {}))
            .unwrap()
    };
    let sa = run(a.path(), 1);
    let sb = run(b.path(), 3);
    assert_eq!(sa.frames, 30);
    assert_eq!(sa.sessions, 3);
    assert_eq!(sa.positives, sb.positives);
    let (fa, fb) = (read_all(a.path()), read_all(b.path()));
    assert_eq!(
        fa.len(),
        30 + 4,
        "{:?}",
        fa.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert!(fa == fb, "outputs differ between 1 and 3 threads");
    let ds = curb_data::Dataset::open(a.path());
    assert!(ds.is_ok(), "{:?}", ds.err());
}

#[test]
fn unpaired_streams_have_separate_sessions() {
    let mut cfg = SimConfig::default();
    cfg.camera.width = 32;
    cfg.camera.height = 32;
    cfg.frames_per_session = 8;
    cfg.unpaired = true;
    let dir = tempfile::tempdir().unwrap();
    simulate(&cfg, dir.path(), 16, 3, &mut |_| {}).unwrap();
    let cam = std::fs::read_to_string(dir.path().join("camera.csv")).unwrap();
    let led = std::fs::read_to_string(dir.path().join("leddar.csv")).unwrap();
    assert!(cam.lines().skip(1).all(|l| l.contains(",cam0")), "{cam}");
    assert!(led.lines().skip(1).all(|l| l.contains(",led0")), "{led}");
    assert_eq!(cam.lines().count(), 17);
    assert_eq!(led.lines().count(), 17);
}

/// FNV-1a 64 over every file's relative path, a NUL and its bytes, in path order.
fn fingerprint(dir: &Path) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (rel, bytes) in read_all(dir) {
        for b in rel.bytes().chain([0u8]).chain(bytes) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

#[test]
fn default_datasets_match_their_reference_fingerprints() {
    // References made by the simulator before domain variety existed
    // (`curbfuse simulate --frames 40 --seed 5` and `--frames 30 --seed 3 --unpaired`): with the
    // switch off every byte of the dataset stays the same.
    let dir = tempfile::tempdir().unwrap();
    simulate(&SimConfig::default(), dir.path(), 40, 5, &mut |_| {}).unwrap();
    assert_eq!(fingerprint(dir.path()), 0x8288_1c48_167c_dc5b);
    let cfg = SimConfig {
        unpaired: true,
        ..SimConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    simulate(&cfg, dir.path(), 30, 3, &mut |_| {}).unwrap();
    assert_eq!(fingerprint(dir.path()), 0xf263_eeb4_ab3c_9507);
}

fn variety_cfg() -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.variety.enabled = true;
    cfg.camera.width = 48;
    cfg.camera.height = 48;
    cfg.frames_per_session = 10;
    cfg
}

#[test]
fn variety_changes_the_sensors_not_the_scenes() {
    let off = SimConfig {
        variety: Default::default(),
        ..variety_cfg()
    };
    let (a, b) = (
        Simulator::new(off).unwrap(),
        Simulator::new(variety_cfg()).unwrap(),
    );
    let mut heights = Vec::new();
    let mut changed = 0;
    for i in [0u64, 15, 25, 35] {
        let (fa, fb) = (a.frame(9, i), b.frame(9, i));
        assert_eq!(fa.scene.kind, fb.scene.kind);
        assert_eq!(fa.scene.edge, fb.scene.edge);
        assert_eq!(fa.label, fb.label);
        changed += usize::from(fa.leddar.distances != fb.leddar.distances);
        changed += usize::from(fa.image != fb.image);
        let g = b.leddar_geometry(9, fb.place.session);
        let v = &variety_cfg().variety;
        assert!((v.leddar_height_m[0]..=v.leddar_height_m[1]).contains(&g.mount_height_m));
        // The frame was simulated with the walk's mounting.
        let bounce = f64::from(fb.truth.leddar.sensor_height_m) - g.mount_height_m;
        assert!(
            bounce.abs() <= variety_cfg().scene.height_jitter_m + 1e-6,
            "{bounce}"
        );
        let pitch = f64::from(fb.truth.leddar.depression_deg[0]) - g.channel_depression_deg[0];
        assert!(
            pitch.abs() <= variety_cfg().scene.pitch_jitter_deg + 1e-4,
            "{pitch}"
        );
        heights.push(g.mount_height_m);
    }
    assert_eq!(changed, 8, "every frame's Leddar and image differ");
    heights.dedup();
    assert_eq!(
        heights.len(),
        4,
        "each walk draws its own mounting: {heights:?}"
    );
}

#[test]
fn variety_dataset_records_each_walks_mounting() {
    let cfg = variety_cfg();
    let dir = tempfile::tempdir().unwrap();
    simulate(&cfg, dir.path(), 25, 4, &mut |_| {}).unwrap();
    let ds = curb_data::Dataset::open(dir.path()).unwrap();
    let sim = Simulator::new(cfg.clone()).unwrap();
    assert_eq!(ds.meta.leddar_sessions.len(), 3);
    for (s, e) in ds.meta.leddar_sessions.iter().enumerate() {
        assert_eq!(e.session, format!("s{s:04}"));
        assert_eq!(e.leddar, sim.leddar_geometry(4, s as u64));
        assert_eq!(ds.geometry_for_session(Some(&e.session)), e.leddar);
    }
    assert_ne!(ds.meta.leddar_sessions[0], ds.meta.leddar_sessions[1]);
    // Reproducible, and the switch is in simulate.toml.
    let again = tempfile::tempdir().unwrap();
    simulate(&cfg, again.path(), 25, 4, &mut |_| {}).unwrap();
    assert_eq!(fingerprint(dir.path()), fingerprint(again.path()));
    let prov = std::fs::read_to_string(dir.path().join("simulate.toml")).unwrap();
    assert!(
        prov.contains("[config.variety]") && prov.contains("enabled = true"),
        "{prov}"
    );
}

#[test]
fn litter_echoes_lie_above_the_pavement_and_are_outliers() {
    let cfg = clean_cfg();
    let mut s = flat_scene();
    s.litter = crate::variety::Litter {
        fraction: 1.0,
        height_m: 0.05,
    };
    let unit = crate::variety::LeddarUnit {
        range_offset_m: 0.0,
        weak_amplitude: 0.0,
    };
    let (r, t) =
        crate::leddar::simulate_leddar_unit(&cfg.leddar, Some(&unit), &s, &mut frame_rng(1, 0));
    let h = cfg.leddar.mount_height_m as f32;
    let truth = crate::truth_of(&s, t);
    for (i, a) in angles(&cfg).iter().enumerate() {
        let z = h - r.distances[i].unwrap() * a.sin();
        assert!(
            (0.015 - 1e-4..=0.05 + 1e-4).contains(&z),
            "channel {i}: {z}"
        );
        assert!(truth.leddar.litter[i] && truth.outlier[i]);
    }
    // Without a unit (the fixed model) the same scene has no litter echoes.
    let (_, t) = simulate_leddar(&cfg.leddar, &s, &mut frame_rng(1, 0));
    assert!(t.litter.iter().all(|b| !b));
}

#[test]
fn weak_echoes_are_noisier_and_the_offset_biases_every_range() {
    let mut cfg = clean_cfg();
    cfg.leddar.range_noise_m = 0.01;
    let s = flat_scene();
    let spread = |weak: f32, offset: f32| {
        let unit = crate::variety::LeddarUnit {
            range_offset_m: offset,
            weak_amplitude: weak,
        };
        let (mut sum, mut sq, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..200 {
            let (r, t) = crate::leddar::simulate_leddar_unit(
                &cfg.leddar,
                Some(&unit),
                &s,
                &mut frame_rng(2, k),
            );
            // The farthest channel (14°): the weakest echo.
            let e = f64::from(r.distances[0].unwrap() - t.true_range_m[0]);
            sum += e;
            sq += e * e;
            n += 1.0;
        }
        let mean = sum / n;
        (mean, (sq / n - mean * mean).sqrt())
    };
    let (m0, sd0) = spread(0.0, 0.0);
    let (m1, sd1) = spread(200.0, 0.03);
    assert!(m0.abs() < 0.004 && (m1 - 0.03).abs() < 0.02, "{m0} {m1}");
    assert!(sd1 > 2.0 * sd0, "weak-echo noise {sd1} vs {sd0}");
}
