//! Reader conformance on the real recordings beside the checkout (`../shared/real/lidar`):
//! every frame is read with its published point count and the ring count of its sensor, and the
//! labelled SemanticKITTI frame is scored against its curb proxy. Skips with one line when the
//! recordings are not there.
#![allow(clippy::unwrap_used)]
use std::path::{Path, PathBuf};

use curb_lidar::cloud::{self, Format, LaserTable, RingSource};
use curb_lidar::sensor::{self, SensorKind};

fn real_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/real/lidar");
    if d.is_dir() {
        Some(d)
    } else {
        println!("skipped: no real recordings at {}", d.display());
        None
    }
}

/// Median elevation (degrees) of each ring, lowest ring first.
fn ring_elevations(c: &cloud::Cloud) -> Vec<f32> {
    let n = c
        .points
        .iter()
        .map(|p| p.ring as usize + 1)
        .max()
        .unwrap_or(0);
    let mut by: Vec<Vec<f32>> = vec![Vec::new(); n];
    for p in &c.points {
        by[p.ring as usize].push(p.z.atan2((p.x * p.x + p.y * p.y).sqrt()).to_degrees());
    }
    by.into_iter()
        .filter(|v| !v.is_empty())
        .map(|mut v| {
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        })
        .collect()
}

/// One shared frame and what reading it must give.
struct Expect {
    name: &'static str,
    points: usize,
    rings: std::ops::RangeInclusive<usize>,
    source: RingSource,
    intensity_scale: f32,
    sensor: SensorKind,
}

const fn row(
    name: &'static str,
    points: usize,
    rings: std::ops::RangeInclusive<usize>,
    source: RingSource,
    intensity_scale: f32,
    sensor: SensorKind,
) -> Expect {
    Expect {
        name,
        points,
        rings,
        source,
        intensity_scale,
        sensor,
    }
}

#[test]
fn every_real_frame_reads_with_its_point_and_ring_count() {
    use RingSource::{File, ScanOrder};
    use SensorKind::{Hdl32e, Hdl64e, Vlp16};
    let Some(d) = real_dir() else { return };
    // The two raw frames of drive 0042 lack their top lasers (nothing returned above the
    // horizon): 58 of 64 rings.
    let frames = [
        row(
            "kitti_odometry_00_000000.bin",
            124_668,
            64..=64,
            ScanOrder,
            1.0,
            Hdl64e,
        ),
        row(
            "kitti_raw_2011_10_03_0042_0000000280.bin",
            89_801,
            56..=64,
            ScanOrder,
            1.0,
            Hdl64e,
        ),
        row(
            "kitti_raw_2011_10_03_0042_0000000428.bin",
            82_928,
            56..=64,
            ScanOrder,
            1.0,
            Hdl64e,
        ),
        row(
            "kitti_raw_2011_10_03_0042_0000000917.bin",
            109_515,
            64..=64,
            ScanOrder,
            1.0,
            Hdl64e,
        ),
        row(
            "semantickitti_000000.bin",
            123_389,
            64..=64,
            ScanOrder,
            1.0,
            Hdl64e,
        ),
        row(
            "nuscenes_n015_LIDAR_TOP_1532402927647951.pcd.bin",
            34_688,
            32..=32,
            File,
            255.0,
            Hdl32e,
        ),
        row("hdl32_street.pcd", 58_072, 32..=32, File, 255.0, Hdl32e),
        row("vlp16_yard.pcd", 26_926, 16..=16, File, 255.0, Vlp16),
    ];
    for e in frames {
        let name = e.name;
        let c = cloud::read_cloud(&d.join(name), &LaserTable::hdl64e()).unwrap();
        let el = ring_elevations(&c);
        println!(
            "{name}: {}; mount {:?}",
            c.summary(),
            sensor::estimate_mount(&c.points)
        );
        assert_eq!(c.points.len() + c.skipped_nan, e.points, "{name}");
        assert!(
            e.rings.contains(&c.ring_count()),
            "{name}: {} rings",
            c.ring_count()
        );
        assert_eq!(c.ring_source, e.source, "{name}");
        assert_eq!(c.intensity_scale, e.intensity_scale, "{name}");
        assert!(
            c.points.iter().all(|p| (0.0..=1.0).contains(&p.intensity)),
            "{name}"
        );
        // Ring 0 is the lowest beam: median elevations rise with the ring (a few inversions at
        // most, where neighbouring lasers of two blocks interleave).
        let inversions = el.windows(2).filter(|w| w[1] < w[0] - 0.05).count();
        assert!(
            inversions <= el.len() / 16,
            "{name}: {inversions} inversions {el:?}"
        );
        assert_eq!(SensorKind::detect(&c.points), Some(e.sensor), "{name}");
    }
}

#[test]
fn nuscenes_frame_is_not_misread_as_kitti() {
    let Some(d) = real_dir() else { return };
    let f = d.join("nuscenes_n015_LIDAR_TOP_1532402927647951.pcd.bin");
    let t = LaserTable::hdl64e();
    let e = cloud::read_cloud_as(&f, Some(Format::Kitti), &t).unwrap_err();
    assert!(e.to_string().contains("--format nuscenes"), "{e}");
    let c = cloud::read_cloud_as(&f, Some(Format::Nuscenes), &t).unwrap();
    assert_eq!(c.points.len(), 34_688);
    let e = cloud::read_cloud_as(
        &d.join("semantickitti_000000.bin"),
        Some(Format::Nuscenes),
        &t,
    )
    .unwrap_err();
    assert!(e.to_string().contains("read as nuScenes"), "{e}");
}

#[test]
fn kitti_spurious_returns_far_below_the_ground_are_read_and_counted() {
    let Some(d) = real_dir() else { return };
    let c = cloud::read_cloud(
        &d.join("kitti_raw_2011_10_03_0042_0000000280.bin"),
        &LaserTable::hdl64e(),
    )
    .unwrap();
    let deep = c.points.iter().filter(|p| p.z < -5.0).count();
    assert!(deep > 1000, "{deep}");
}

#[test]
fn the_semantickitti_proxy_has_both_sides_and_its_driveways_are_left_out_of_the_stepped_recall() {
    let Some(d) = real_dir() else { return };
    use curb_lidar::eval::{self, EvalParams, Side};
    let refs = eval::read_reference(&d.join("semantickitti_000000_curb_proxy.csv")).unwrap();
    assert_eq!(refs.len(), 4_865);
    let road = refs.iter().filter(|r| r.side == Some(Side::Road)).count();
    let raised = refs.iter().filter(|r| r.side == Some(Side::Raised)).count();
    assert_eq!(road + raised, refs.len(), "every point has its side");
    assert!(road > 1000 && raised > 1000, "{road} {raised}");
    let c = cloud::read_cloud(&d.join("semantickitti_000000.bin"), &LaserTable::hdl64e()).unwrap();
    // With no detection, the crossings are still counted: some of them are level (driveways,
    // ramps), the rest have a curb's step.
    let s = eval::score_reference(&[], &c.points, &refs, &EvalParams::default());
    let t = s.stepped.unwrap();
    assert_eq!(s.all.found + t.found, 0);
    assert!(
        t.samples > s.all.samples / 4 && t.samples < s.all.samples,
        "{} of {}",
        t.samples,
        s.all.samples
    );
}

#[test]
fn the_default_detector_finds_most_stepped_curbs_of_the_semantickitti_frame() {
    let Some(d) = real_dir() else { return };
    use curb_lidar::eval::{self, EvalParams};
    use curb_lidar::pipeline::{self, DetectParams, Method, MountSpec, SensorChoice};
    let refs = eval::read_reference(&d.join("semantickitti_000000_curb_proxy.csv")).unwrap();
    let c = cloud::read_cloud(&d.join("semantickitti_000000.bin"), &LaserTable::hdl64e()).unwrap();
    let p = SensorChoice::of(None, &c.points).params(&DetectParams::default());
    let fit = curb_lidar::profile::default_fit(&p.profile).unwrap();
    let (det, _) = pipeline::detect_scan(&c.points, Method::Igpr, &p, &*fit, &MountSpec::default());
    let s = eval::score_reference(&det.curbs, &c.points, &refs, &EvalParams::default());
    let t = s.stepped.unwrap();
    // A floor under the README's figures (F 0.650, 0.750 over the stepped crossings, recall
    // 0.807 there), which the road profile's seeding, its fill and the chain test each move by
    // several points.
    assert!(s.all.f() > 0.6, "{:?}", s.all);
    assert!(t.f() > 0.7 && t.recall() > 0.75, "{t:?}");
}
