//! Point clouds: KITTI velodyne `.bin` ([`kitti`]), PCD ASCII and binary ([`pcd`]) and CSV
//! ([`csv`]) readers and writers, one module per format, and ring recovery from the elevation
//! angle with a laser table ([`rings`], HDL-64E by default).
use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

pub mod csv;
mod fields;
pub mod kitti;
pub mod pcd;
pub mod rings;

pub use self::csv::{parse_csv, read_csv, write_csv};
pub use kitti::{parse_kitti, read_kitti, write_kitti};
pub use pcd::{parse_pcd, read_pcd, write_pcd};
pub use rings::LaserTable;

/// Ring value meaning "not known yet" (filled by [`LaserTable::assign_rings`]).
pub const NO_RING: u16 = u16::MAX;

/// One LiDAR return in the sensor frame (metres; x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres (the road is near −mount height).
    pub z: f32,
    /// Reflectance as stored in the file (0 when absent).
    pub intensity: f32,
    /// Laser index ordered by elevation, 0 = lowest beam.
    pub ring: u16,
}

/// A scan: its points and what the reader skipped.
#[derive(Debug, Clone, Default)]
pub struct Cloud {
    /// Valid points.
    pub points: Vec<Point>,
    /// Records skipped because a coordinate was NaN or infinite.
    pub skipped_nan: usize,
    /// True when the ring index came from the file.
    pub ring_from_file: bool,
}

fn finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Write `bytes` to a temporary file beside `path`, then rename it into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp~");
    {
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
        f.sync_all().map_err(|e| Error::io(&tmp, e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Read a scan by its extension: `.bin` (KITTI), `.pcd`, `.csv`.
pub fn read_cloud(path: &Path, table: &LaserTable) -> Result<Cloud> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("bin") => read_kitti(path, table),
        Some("pcd") => read_pcd(path, table),
        Some("csv") => read_csv(path, table),
        _ => Err(Error::format(
            path,
            0,
            "unknown point-cloud format (expected .bin, .pcd or .csv)",
        )),
    }
}

/// True when `path` has a point-cloud extension this crate reads.
pub fn is_cloud_file(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref(),
        Some("bin" | "pcd" | "csv")
    )
}

/// Fifty points on a 10 m arc with rings from the HDL-64E table, for the format tests.
#[cfg(test)]
pub(crate) fn test_points() -> Vec<Point> {
    let t = LaserTable::hdl64e();
    let mut v: Vec<Point> = (0..50)
        .map(|i| {
            let a = i as f32 * 0.1;
            Point {
                x: 10.0 * a.cos(),
                y: 10.0 * a.sin(),
                z: -1.7 + 0.01 * i as f32,
                intensity: i as f32,
                ring: 0,
            }
        })
        .collect();
    t.assign_rings(&mut v);
    v
}
