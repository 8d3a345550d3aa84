//! Leddar curb features on synthetic frames with a known step and injected spurious returns.
use curb_data::{LeddarDistances, LeddarGeometry};
use curb_igpr::GpError;
use curb_igpr::leddar::{FeatureStatus, LeddarAnalysis};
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

/// Analyse `d` and assert that every channel in `outliers` has a point that the fit rejects and
/// that a step `drop_m` high is found (height within `tol_m`); the analysis, for more checks.
fn outliers_and_step(
    ex: &FeatureExtractor,
    d: &LeddarDistances,
    outliers: &[usize],
    drop_m: f64,
    tol_m: f64,
) -> Result<LeddarAnalysis, Box<dyn std::error::Error>> {
    let a = ex.analyse(d)?;
    let fit = a.fit.as_ref().ok_or("no fit")?;
    for &c in outliers {
        let k = a
            .points
            .iter()
            .position(|p| p.channel == c)
            .ok_or("no point for an outlier channel")?;
        assert!(!fit.inliers[k], "outlier channel {c} kept");
    }
    assert_eq!(a.features.step_detected, Some(true));
    let h = a.features.step_height_m.ok_or("height")?;
    assert!((h - drop_m).abs() <= tol_m, "height {h} vs {drop_m}");
    Ok(a)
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
    let channels: Vec<usize> = spur.iter().map(|s| s.0).collect();
    let a = outliers_and_step(&ex, &d, &channels, 0.12, 0.015)?;
    assert!(a.features.n_above.is_some_and(|n| n >= 3));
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
    let ex = extractor(&g).expect("default geometry must validate");
    let mut d = frame(&g, 10.0, 0.0, 0.0);
    d[3] = Some(f32::NAN);
    assert!(matches!(
        ex.features(&d),
        Err(Error::Gp(GpError::NonFinite { index: 3, .. }))
    ));
    d[3] = Some(-1.0);
    assert!(matches!(
        ex.features(&d),
        Err(Error::Gp(GpError::InvalidHyperParameter { .. }))
    ));
    let mut bad = g.clone();
    bad.mount_height_m = 0.0;
    assert!(matches!(
        extractor(&bad),
        Err(Error::Gp(GpError::InvalidHyperParameter {
            name: "mount_height_m",
            ..
        }))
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
        Err(Error::Gp(GpError::InvalidHyperParameter {
            name: "t_d",
            ..
        }))
    ));
}

/// Distances for a walker pitched `pitch_deg` (nose down) with the sensor `bounce_m` above its
/// nominal height: pavement up to `edge_m` (true forward distance), then `drop_m` lower.
fn posed_frame(
    g: &LeddarGeometry,
    edge_m: f64,
    drop_m: f64,
    pitch_deg: f64,
    bounce_m: f64,
) -> LeddarDistances {
    let mut d = [None; 16];
    let h = g.mount_height_m + bounce_m;
    for (c, a) in g.channel_depression_deg.iter().enumerate() {
        let a = (a + pitch_deg).to_radians();
        let depth = if h / a.tan() > edge_m { h + drop_m } else { h };
        d[c] = Some((depth / a.sin()) as f32);
    }
    d
}

#[test]
fn pitch_and_bounce_do_not_bias_the_drop() -> R {
    // ±2° of pitch tilts the pavement by ±3.5 cm per metre in the sensor frame; the height is
    // measured between two parallel lines, so pitch alone leaves it within a few mm (the old
    // profile-residual median was off by 2–4 cm here, and missed the 6 cm drop far out). A
    // bounce of the sensor is what the prior on the pavement height at the walker
    // (`walker_height_sd_m`) weighs against the returns: within that prior's spread it moves
    // the height by less than a centimetre (the goal is 1.5 cm).
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    for (bounce, tol) in [(0.0, 0.005), (0.015, 0.01), (-0.015, 0.01)] {
        for pitch in [-2.0, 2.0] {
            for (edge, drop) in [(1.4, 0.10), (2.4, 0.06), (2.0, 0.15)] {
                let f = ex.features(&posed_frame(&g, edge, drop, pitch, bounce))?;
                let tag = format!("pitch {pitch} bounce {bounce} edge {edge} drop {drop}: {f:?}");
                assert_eq!(f.step_detected, Some(true), "{tag}");
                let h = f.step_height_m.ok_or("height")?;
                let dist = f.step_distance_m.ok_or("distance")?;
                assert!((h - drop).abs() <= tol, "{tag}");
                assert!((dist - edge).abs() <= 0.10, "{tag}");
                let s = f.slope.ok_or("slope")?;
                assert!((s - pitch.to_radians().tan()).abs() < 0.01, "{tag}");
            }
        }
    }
    Ok(())
}

#[test]
fn echo_over_the_road_at_pavement_level_is_an_outlier() -> R {
    // A leaf over the road at exactly the pavement height looks like pavement to a profile;
    // beyond a lower return it can only be spurious (the curb face is hidden).
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    let mut d = frame(&g, 1.8, 0.12, 0.004);
    let c = 4; // 22°: flat-ground footprint 2.23 m, beyond the edge; channels 5–0 see the road
    d[c] = Some((g.mount_height_m / g.channel_depression_deg[c].to_radians().sin()) as f32);
    outliers_and_step(&ex, &d, &[c], 0.12, 0.01)?;
    Ok(())
}

#[test]
fn a_single_deep_return_is_a_drop_a_shallow_one_is_not() -> R {
    // Edge at 3.3 m: only channel 0 (14°, 3.61 m) sees beyond it.
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    let f = ex.features(&frame(&g, 3.3, 0.12, 0.004))?;
    assert_eq!(f.step_detected, Some(true), "{f:?}");
    assert!(f.step_height_m.is_some_and(|h| (h - 0.12).abs() <= 0.015));
    let f = ex.features(&frame(&g, 3.3, 0.04, 0.004))?;
    assert_eq!(f.step_detected, Some(false), "{f:?}");
    Ok(())
}

#[test]
fn the_test_above_the_profile_is_stricter_than_below() -> R {
    // Spurious echoes are always nearer than the ground, i.e. above it: a return 3 cm above
    // flat pavement is an outlier (t_d_above = 2.3), one 2.5 cm below stays on the profile.
    let g = LeddarGeometry::default();
    let ex = extractor(&g)?;
    let mut d = frame(&g, 10.0, 0.0, 0.0);
    let sin = |c: usize| g.channel_depression_deg[c].to_radians().sin();
    d[8] = Some(((g.mount_height_m - 0.03) / sin(8)) as f32);
    d[11] = Some(((g.mount_height_m + 0.025) / sin(11)) as f32);
    let a = ex.analyse(&d)?;
    let fit = a.fit.as_ref().ok_or("no fit")?;
    let at = |c: usize| a.points.iter().position(|p| p.channel == c).ok_or("point");
    assert!(!fit.inliers[at(8)?], "3 cm above kept: {:?}", a.residuals);
    assert!(
        fit.inliers[at(11)?],
        "2.5 cm below rejected: {:?}",
        a.residuals
    );
    assert_eq!(a.features.step_detected, Some(false));
    Ok(())
}

/// The parameters without the drop's significance test (every drop the ground model finds
/// counts), to show what the test rejects.
fn untested() -> LeddarParams {
    LeddarParams {
        step_z: 0.0,
        step_walker_points: 0,
        ..LeddarParams::default()
    }
}

/// Move the echo of channel `c` to a point `dz` higher on the same beam (litter, a weak far
/// echo's noise when negative).
fn lift(g: &LeddarGeometry, d: &mut LeddarDistances, c: usize, dz: f64) {
    let s = g.channel_depression_deg[c].to_radians().sin();
    if let Some(v) = d[c] {
        d[c] = Some((f64::from(v) - dz / s) as f32);
    }
}

#[test]
fn litter_in_front_of_flat_pavement_is_no_drop() -> R {
    let g = LeddarGeometry::default();
    let mut d = frame(&g, 10.0, 0.0, 0.004);
    // Vegetation 6 cm high under the two nearest beams (channels 15 and 16).
    lift(&g, &mut d, 14, 0.06);
    lift(&g, &mut d, 15, 0.06);
    let old = FeatureExtractor::new(&g, untested())?.features(&d)?;
    assert_eq!(
        old.step_detected,
        Some(true),
        "the untested fit calls it a drop"
    );
    let f = extractor(&g)?.features(&d)?;
    assert_eq!(f.step_detected, Some(false), "{f:?}");
    // A real 8 cm drop just past the two nearest returns is still found.
    let edge = g.mount_height_m / 41f64.to_radians().tan();
    let f = extractor(&g)?.features(&frame(&g, edge, 0.08, 0.004))?;
    assert_eq!(f.step_detected, Some(true), "{f:?}");
    Ok(())
}

#[test]
fn a_weak_far_echo_low_by_its_noise_is_no_drop() -> R {
    let g = LeddarGeometry::default();
    let mut d = frame(&g, 10.0, 0.0, 0.004);
    // The two farthest echoes (14°, 16°), 5 cm low: a drop when they are strong, within the
    // range noise of echoes this weak (about 1.5 σ of it seen from above).
    lift(&g, &mut d, 0, -0.05);
    lift(&g, &mut d, 1, -0.05);
    let mut amps = [100.0f32; 16];
    amps[0] = 0.2;
    amps[1] = 0.2;
    let strong = extractor(&g)?.analyse_with_amplitudes(&d, Some(&[100.0; 16]))?;
    assert_eq!(strong.features.step_detected, Some(true));
    assert_eq!(extractor(&g)?.features(&d)?, strong.features);
    let a = extractor(&g)?.analyse_with_amplitudes(&d, Some(&amps))?;
    assert_eq!(a.features.step_detected, Some(false), "{:?}", a.features);
    // The same two echoes 12 cm low are a drop whatever their amplitude.
    let edge = g.mount_height_m / 17f64.to_radians().tan();
    let a = extractor(&g)?.analyse_with_amplitudes(&frame(&g, edge, 0.12, 0.004), Some(&amps))?;
    assert_eq!(a.features.step_detected, Some(true), "{:?}", a.features);
    Ok(())
}
