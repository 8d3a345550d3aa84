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
