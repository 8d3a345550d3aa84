//! Reader conformance on the real recordings beside the checkout (`../shared/real/lidar`):
//! every frame is read with its published point count and the ring count of its sensor. Skips
//! with one line when the recordings are not there.
#![allow(clippy::unwrap_used)]
use std::path::{Path, PathBuf};

use curb_lidar::cloud::{self, Format, LaserTable, RingSource};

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

#[test]
fn every_real_frame_reads_with_its_point_and_ring_count() {
    let Some(d) = real_dir() else { return };
    // (file, points, rings, ring source, intensity scale)
    let table: [(
        &str,
        usize,
        std::ops::RangeInclusive<usize>,
        RingSource,
        f32,
    ); 8] = [
        (
            "kitti_odometry_00_000000.bin",
            124_668,
            64..=64,
            RingSource::ScanOrder,
            1.0,
        ),
        (
            "kitti_raw_2011_10_03_0042_0000000280.bin",
            89_801,
            56..=64,
            RingSource::ScanOrder,
            1.0,
        ),
        (
            "kitti_raw_2011_10_03_0042_0000000428.bin",
            82_928,
            56..=64,
            RingSource::ScanOrder,
            1.0,
        ),
        (
            "kitti_raw_2011_10_03_0042_0000000917.bin",
            109_515,
            60..=64,
            RingSource::ScanOrder,
            1.0,
        ),
        (
            "semantickitti_000000.bin",
            123_389,
            64..=64,
            RingSource::ScanOrder,
            1.0,
        ),
        (
            "nuscenes_n015_LIDAR_TOP_1532402927647951.pcd.bin",
            34_688,
            32..=32,
            RingSource::File,
            255.0,
        ),
        ("hdl32_street.pcd", 58_072, 32..=32, RingSource::File, 255.0),
        ("vlp16_yard.pcd", 26_926, 16..=16, RingSource::File, 255.0),
    ];
    for (name, points, rings, source, scale) in table {
        let c = cloud::read_cloud(&d.join(name), &LaserTable::hdl64e()).unwrap();
        let el = ring_elevations(&c);
        println!(
            "{name}: {}; ring elevations {:?}",
            c.summary(),
            el.iter()
                .map(|e| (e * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
        assert_eq!(c.points.len() + c.skipped_nan, points, "{name}");
        assert!(
            rings.contains(&c.ring_count()),
            "{name}: {} rings",
            c.ring_count()
        );
        assert_eq!(c.ring_source, source, "{name}");
        assert_eq!(c.intensity_scale, scale, "{name}");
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
