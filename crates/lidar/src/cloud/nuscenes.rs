//! nuScenes lidar `.pcd.bin`: little-endian f32 x, y, z, intensity (0–255), ring per 20-byte
//! record, in the nuScenes LIDAR_TOP frame (x right, y forward, z up).
use std::path::Path;

use super::{Cloud, Format, Point, RingSource, finite, read_bytes, write_atomic};
use crate::error::{Error, Result};

const RECORD: usize = 20;

fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Read a nuScenes `.pcd.bin`. Points are turned into this crate's frame (x forward, y left:
/// x = y_file, y = −x_file); rings come from the file. A size that is not a multiple of 20
/// bytes, or a ring that is not a whole number in 0–255 (a KITTI file read as nuScenes), is
/// refused.
pub fn read_nuscenes(path: &Path) -> Result<Cloud> {
    let b = read_bytes(path)?;
    parse_nuscenes(path, &b)
}

/// Parse nuScenes `.pcd.bin` bytes (see [`read_nuscenes`]); `path` is only used in errors.
pub fn parse_nuscenes(path: &Path, b: &[u8]) -> Result<Cloud> {
    if !b.len().is_multiple_of(RECORD) {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            format: Format::Nuscenes.describe(),
            record: b.len() / RECORD,
            bytes: b.len(),
            record_size: RECORD,
        });
    }
    let mut cloud = Cloud::new(Format::Nuscenes);
    cloud.points.reserve(b.len() / RECORD);
    for (k, rec) in b.chunks_exact(RECORD).enumerate() {
        let ring = f32_at(rec, 16);
        if !(ring.is_finite() && ring.fract() == 0.0 && (0.0..=255.0).contains(&ring)) {
            return Err(Error::format(
                path,
                0,
                format!(
                    "read as {}: record {k}: field `ring` is {ring}, not a whole number in 0–255, so this is not a nuScenes scan (a KITTI .bin has 4 float32 a point: --format kitti)",
                    Format::Nuscenes.describe()
                ),
            ));
        }
        let p = Point {
            x: f32_at(rec, 4),
            y: -f32_at(rec, 0),
            z: f32_at(rec, 8),
            intensity: f32_at(rec, 12),
            ring: ring as u16,
        };
        if finite(&p) {
            cloud.points.push(p);
        } else {
            cloud.skipped_nan += 1;
        }
    }
    // nuScenes numbers its 32 lasers from the lowest beam up, as this crate does.
    cloud.ring_source = RingSource::File;
    cloud.normalize_intensity();
    Ok(cloud)
}

/// Write points as a nuScenes `.pcd.bin` (back in its frame: x right, y forward; intensity
/// scaled to 0–255).
pub fn write_nuscenes(path: &Path, points: &[Point]) -> Result<()> {
    let mut b = Vec::with_capacity(points.len() * RECORD);
    for p in points {
        for v in [-p.y, p.x, p.z, p.intensity * 255.0, p.ring as f32] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &b)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::{LaserTable, parse_kitti, read_cloud_as, test_points as pts};

    #[test]
    fn nuscenes_round_trip_by_extension_and_by_format() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.pcd.bin");
        let mut v = pts();
        for (i, q) in v.iter_mut().enumerate() {
            q.intensity = (i * 5) as f32 / 255.0;
        }
        write_nuscenes(&p, &v).unwrap();
        let t = LaserTable::hdl64e();
        let c = read_cloud_as(&p, None, &t).unwrap();
        assert_eq!(c.format, Format::Nuscenes);
        assert_eq!(c.points.len(), v.len());
        assert_eq!(c.intensity_scale, 255.0);
        for (a, b) in c.points.iter().zip(&v) {
            assert_eq!((a.x, a.y, a.z, a.ring), (b.x, b.y, b.z, b.ring));
            assert!((a.intensity - b.intensity).abs() < 1e-6);
        }
        let q = d.path().join("renamed.dat");
        std::fs::copy(&p, &q).unwrap();
        let c = read_cloud_as(&q, Some(Format::Nuscenes), &t).unwrap();
        assert_eq!(c.points.len(), v.len());
        assert!(read_cloud_as(&q, None, &t).is_err());
    }

    #[test]
    fn kitti_bytes_read_as_nuscenes_are_refused_and_sizes_checked() {
        // 5 KITTI records = 80 bytes, a multiple of 20 too.
        let mut b = Vec::new();
        for i in 0..5 {
            for v in [10.3f32 + i as f32, 2.7, -1.73, 0.25] {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        assert!(parse_kitti(Path::new("k.bin"), &b, &LaserTable::hdl64e()).is_ok());
        let e = parse_nuscenes(Path::new("k.pcd.bin"), &b).unwrap_err();
        assert!(e.to_string().contains("field `ring`"), "{e}");
        let e = parse_nuscenes(Path::new("k.pcd.bin"), &b[..70]).unwrap_err();
        assert!(e.to_string().contains("read as nuScenes"), "{e}");
    }
}
