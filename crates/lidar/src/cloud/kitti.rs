//! KITTI velodyne `.bin`: little-endian f32 x, y, z, intensity per 16-byte record.
use std::path::Path;

use super::{
    Cloud, Format, LaserTable, NO_RING, Point, RingSource, finite, read_bytes, rings_from_order,
    write_atomic,
};
use crate::error::{Error, Result};

fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Read a KITTI velodyne `.bin` (little-endian f32 x, y, z, intensity per record). Rings are not
/// stored in the format; they are recovered from the file order (one laser after another, see
/// [`rings_from_order`]), else from the elevation with `table`. A file whose size is not a
/// multiple of 16 bytes, or whose intensities are negative (a nuScenes `.pcd.bin` read as
/// KITTI puts coordinates there), is refused.
pub fn read_kitti(path: &Path, table: &LaserTable) -> Result<Cloud> {
    let b = read_bytes(path)?;
    parse_kitti(path, &b, table)
}

/// Parse KITTI `.bin` bytes (see [`read_kitti`]); `path` is only used in errors.
pub fn parse_kitti(path: &Path, b: &[u8], table: &LaserTable) -> Result<Cloud> {
    if !b.len().is_multiple_of(16) {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            format: Format::Kitti.describe(),
            record: b.len() / 16,
            bytes: b.len(),
            record_size: 16,
        });
    }
    let mut cloud = Cloud::new(Format::Kitti);
    cloud.points.reserve(b.len() / 16);
    for rec in b.chunks_exact(16) {
        let p = Point {
            x: f32_at(rec, 0),
            y: f32_at(rec, 4),
            z: f32_at(rec, 8),
            intensity: f32_at(rec, 12),
            ring: NO_RING,
        };
        if finite(&p) {
            cloud.points.push(p);
        } else {
            cloud.skipped_nan += 1;
        }
    }
    let negative = cloud.points.iter().filter(|p| p.intensity < 0.0).count();
    if negative * 100 > cloud.points.len() {
        let hint = if b.len().is_multiple_of(20) {
            "; its size fits a nuScenes .pcd.bin (5 float32 a point): --format nuscenes"
        } else {
            ""
        };
        return Err(Error::format(
            path,
            0,
            format!(
                "read as {}: field `intensity` is negative in {negative} of {} records, so this is not a KITTI scan{hint}",
                Format::Kitti.describe(),
                cloud.points.len()
            ),
        ));
    }
    if rings_from_order(&mut cloud.points).is_some() {
        cloud.ring_source = RingSource::ScanOrder;
    } else {
        table.assign_rings(&mut cloud.points);
        cloud.ring_source = RingSource::Elevation;
    }
    cloud.normalize_intensity();
    Ok(cloud)
}

/// Write points as a KITTI velodyne `.bin` (rings are not stored by the format).
pub fn write_kitti(path: &Path, points: &[Point]) -> Result<()> {
    let mut b = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &b)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::test_points as pts;

    #[test]
    fn kitti_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.bin");
        let v = pts();
        write_kitti(&p, &v).unwrap();
        let c = read_kitti(&p, &LaserTable::hdl64e()).unwrap();
        assert_eq!(c.points, v);
        assert_eq!(c.ring_source, RingSource::Elevation);
        assert_eq!(c.intensity_scale, 1.0);
    }

    #[test]
    fn kitti_truncated_is_rejected() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.bin");
        std::fs::write(&p, [0u8; 16 * 3 + 7]).unwrap();
        let e = read_kitti(&p, &LaserTable::hdl64e()).unwrap_err();
        assert!(matches!(e, Error::Truncated { record: 3, .. }), "{e}");
        assert!(e.to_string().contains("truncated record 3"));
        assert!(e.to_string().contains("KITTI"), "{e}");
    }

    /// A nuScenes-like file (5 floats a point, ring last) whose size is also a multiple of 16.
    fn five_floats(n: usize) -> Vec<u8> {
        let mut b = Vec::new();
        for i in 0..n {
            let a = i as f32 * 0.01;
            for v in [5.0 * a.cos(), 5.0 * a.sin(), -1.8, 40.0, (i % 32) as f32] {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        b
    }

    #[test]
    fn nuscenes_bytes_read_as_kitti_are_refused() {
        let b = five_floats(64);
        assert!(b.len().is_multiple_of(16));
        let e = parse_kitti(Path::new("n.bin"), &b, &LaserTable::hdl64e()).unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains("read as KITTI") && s.contains("--format nuscenes"),
            "{s}"
        );
    }

    #[test]
    fn kitti_nan_skipped_and_counted() {
        let mut b = Vec::new();
        for v in [
            1.0f32,
            2.0,
            -1.0,
            0.0,
            f32::NAN,
            2.0,
            -1.0,
            0.0,
            3.0,
            1.0,
            -1.5,
            0.0,
        ] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let c = parse_kitti(Path::new("x.bin"), &b, &LaserTable::hdl64e()).unwrap();
        assert_eq!(c.points.len(), 2);
        assert_eq!(c.skipped_nan, 1);
    }
}
