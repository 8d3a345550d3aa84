//! Leddar curb features on synthetic frames with a known step and injected spurious returns.
use curb_data::{LeddarDistances, LeddarGeometry};
use curb_igpr::leddar::FeatureStatus;
use curb_igpr::{Error, FeatureExtractor, LeddarParams};

type R = Result<(), Box<dyn std::error::Error>>;

/// Distances for pavement at z = 0 up to `edge_m`, then a surface `drop_m` lower; range noise
/// up to ±`noise_m` (deterministic).
fn frame(g: &LeddarGeometry, edge_m: f64, drop_m: f64, noise_m: f64) -> LeddarDistances {
    let mut d = [None; 16];
    for (c, a) in g.channel_depression_deg.iter().enumerate() {
        let (s, t) = (a.to_radians().sin(), a.to_radians().tan());
        let x_flat = g.mount_height_m / t;
        let h = if x_flat > edge_m {
            g.mount_height_m + drop_m
        } else {
            g.mount_height_m
        };
        let n = noise_m * ((c as f64 * 2.399).sin());
        d[c] = Some((h / s + n) as f32);
    }
    d
}

fn extractor(g: &LeddarGeometry) -> Result<FeatureExtractor, Error> {
    FeatureExtractor::new(g, LeddarParams::default())
}

#[test]
fn flat_pavement_has_no_step() -> R {
    let g = LeddarGeometry::default();
    let f = extractor(&g)?.features(&frame(&g, 10.0, 0.0, 0.005))?;
    assert_eq!(f.status, FeatureStatus::Ok);
    assert_eq!(f.step_detected, Some(false));
    assert_eq!(f.step_height_m, None);
    assert_eq!(f.n_inliers, Some(16));
    assert!(f.residual_rms_m.is_some_and(|r| r < 0.01));
    assert!(f.slope.is_some_and(|s| s.abs() < 0.02));
    Ok(())
}

#[test]
fn drop_height_and_distance_are_recovered() -> R {
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    // Default footprint: 0.93–3.6 m ahead (channels 14°–44°).
    // (A 5 cm drop far out is absorbed as a slope by the l = 1 m profile: see the bench.)
    for (edge, drop) in [(1.5, 0.12), (2.0, 0.15), (1.6, 0.08)] {
        let f = ex.features(&frame(&g, edge, drop, 0.006))?;
        assert_eq!(
            f.step_detected,
            Some(true),
            "edge {edge} drop {drop}: {f:?}"
        );
        let h = f.step_height_m.ok_or("height")?;
        let d = f.step_distance_m.ok_or("distance")?;
        assert!(
            (h - drop).abs() <= 0.015,
            "edge {edge}: height {h} vs {drop}"
        );
        assert!((d - edge).abs() <= 0.10, "edge {edge}: distance {d}");
        assert!(f.n_below.is_some_and(|n| n >= 2));
    }
    Ok(())
}

#[test]
fn spurious_returns_are_outliers() -> R {
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    let mut d = frame(&g, 2.0, 0.12, 0.005);
    // Leaves / dust: echoes at 40 %, 70 % and 85 % of the true range.
    let spur = [(2usize, 0.4f32), (9, 0.7), (14, 0.85)];
    for &(c, k) in &spur {
        d[c] = d[c].map(|v| v * k);
    }
    let a = ex.analyse(&d)?;
    let fit = a.fit.as_ref().ok_or("no fit")?;
    for (k, p) in a.points.iter().enumerate() {
        if spur.iter().any(|s| s.0 == p.channel) {
            assert!(!fit.inliers[k], "spurious channel {} kept", p.channel);
        }
    }
    assert!(a.features.n_above.is_some_and(|n| n >= 3));
    assert_eq!(a.features.step_detected, Some(true));
    let h = a.features.step_height_m.ok_or("height")?;
    assert!((h - 0.12).abs() <= 0.015, "height {h}");
    Ok(())
}

#[test]
fn missing_echoes_give_missing_features_not_nan() -> R {
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    let f = ex.features(&[None; 16])?;
    assert_eq!(f.status, FeatureStatus::TooFewPoints);
    assert_eq!(f.n_no_echo, 16);
    assert!(f.step_detected.is_none() && f.n_inliers.is_none() && f.residual_rms_m.is_none());
    let cells = f.csv_cells();
    assert_eq!(cells[0], "");
    assert_eq!(cells[8], "16");
    assert!(cells.iter().all(|c| !c.contains("NaN")));
    // A few echoes missing still works; beyond max range counts as no echo.
    let mut d = frame(&g, 10.0, 0.0, 0.0);
    d[0] = None;
    d[5] = Some(60.0);
    let f = ex.features(&d)?;
    assert_eq!(f.n_no_echo, 2);
    assert_eq!(f.n_inliers, Some(14));
    Ok(())
}

#[test]
fn bad_distances_and_geometry_are_typed_errors() {
    let g = LeddarGeometry::default();
    let Ok(ex) = extractor(&g) else {
        panic!("default geometry must validate")
    };
    let mut d = frame(&g, 10.0, 0.0, 0.0);
    d[3] = Some(f32::NAN);
    assert!(matches!(
        ex.features(&d),
        Err(Error::NonFinite { index: 3, .. })
    ));
    d[3] = Some(-1.0);
    assert!(matches!(
        ex.features(&d),
        Err(Error::InvalidHyperParameter { .. })
    ));
    let mut bad = g.clone();
    bad.mount_height_m = 0.0;
    assert!(matches!(
        extractor(&bad),
        Err(Error::InvalidHyperParameter {
            name: "mount_height_m",
            ..
        })
    ));
    bad = g.clone();
    bad.channel_depression_deg.pop();
    assert!(extractor(&bad).is_err());
    let p = LeddarParams {
        t_d: -1.0,
        ..LeddarParams::default()
    };
    assert!(matches!(
        FeatureExtractor::new(&g, p),
        Err(Error::InvalidHyperParameter { name: "t_d", .. })
    ));
}
