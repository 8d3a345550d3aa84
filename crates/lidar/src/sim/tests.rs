//! Frames of known scenes: determinism, flat ground, a visible curb.
use super::*;
use crate::cloud::LaserTable;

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
fn a_residential_street_lowers_its_curb_at_driveways_and_leaves_them_out_of_the_truth() {
    let s = SensorModel {
        range_noise_m: 0.0,
        dropout: 0.0,
        ..small_sensor()
    };
    let mut lowered = 0;
    for i in 0..4 {
        let f = simulate_frame(11, i, SceneMix::Residential, &s);
        let sc = &f.scene;
        assert_eq!(sc.kind, SceneKind::Residential);
        let v = sc.verge.as_ref().unwrap();
        assert!(v.from_m > 0.0 && v.to_m > v.from_m, "{v:?}");
        assert!(!sc.lowered.is_empty());
        for l in &sc.lowered {
            assert!(l.to_m > l.from_m && l.lip_m < sc.curb_height_m, "{l:?}");
            // The middle of the stretch, on its edge (probed from both sides of the strip).
            let strip = &sc.strips[l.strip];
            let t = 0.5 * (l.from_m + l.to_m);
            let Some(p) = strip.edges(45.0, 0.05).into_iter().flatten().find(|p| {
                let (side, u) = strip.along(p[0], p[1]);
                side == l.side && (u - t).abs() < 0.05 && sc.is_lowered(p[0], p[1])
            }) else {
                continue;
            };
            if sc.road_dist(p[0], p[1]).0.abs() > 1e-6 {
                continue; // inside another strip (an intersection)
            }
            lowered += 1;
            // The ground 2 cm behind the edge stands at the lip, not the curb, above the road.
            let q = (0..16)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 16.0;
                    (p[0] + 0.02 * a.cos(), p[1] + 0.02 * a.sin())
                })
                .find(|q| !sc.ground(q.0, q.1).1)
                .unwrap();
            assert!(sc.is_lowered(q.0, q.1), "{q:?}");
            let h = sc.ground(q.0, q.1).0 - sc.smooth(q.0, q.1);
            let ramp = (sc.curb_height_m - l.lip_m) * 0.02 / l.ramp_m;
            assert!(
                (h - l.lip_m).abs() <= ramp + 1e-9,
                "{h} at {q:?}, curb {}, {l:?}",
                sc.curb_height_m
            );
            // No truth line passes through the middle of a lowered stretch.
            let d = crate::eval::dist_to_lines(p[0], p[1], &f.truth);
            assert!(d > 0.5, "truth {d} m from a lowered stretch {l:?}");
        }
        // No visible curb sample lies at a lowered stretch.
        for vis in &f.visible {
            assert!(!sc.is_lowered(vis[0], vis[1]), "{vis:?}");
        }
        // The verge is rough: its heights vary by centimetres.
        let hs: Vec<f64> = (0..200)
            .map(|k| v.height(0.37 * k as f64, 0.11 * k as f64))
            .collect();
        let (lo, hi) = hs
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &h| (a.0.min(h), a.1.max(h)));
        assert!(hi - lo > 0.01 && hi - lo <= 2.0 * v.reach_m(), "{lo} {hi}");
    }
    assert!(lowered >= 4, "{lowered} lowered stretches checked");
    // Urban streets keep their curbs whole.
    let u = simulate_frame(11, 0, SceneMix::Urban, &s);
    assert!(u.scene.lowered.is_empty() && u.scene.verge.is_none());
}
