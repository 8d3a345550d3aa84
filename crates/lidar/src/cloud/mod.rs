//! Point clouds: KITTI velodyne `.bin` ([`kitti`]), nuScenes `.pcd.bin` ([`nuscenes`]), PCD
//! ASCII, binary and binary_compressed ([`pcd`]) and CSV ([`csv`]) readers and writers, one
//! module per format; ring recovery from the file order or the elevation angle ([`rings`]);
//! intensities normalized to 0–1 whatever scale the file uses.
use std::path::Path;

use curb_fs::AtPath;

use crate::error::{Error, Result};

pub mod csv;
mod fields;
pub mod kitti;
mod lzf;
pub mod nuscenes;
pub mod pcd;
pub mod rings;

pub use self::csv::{parse_csv, read_csv, write_csv};
pub use kitti::{parse_kitti, read_kitti, write_kitti};
pub use nuscenes::{parse_nuscenes, read_nuscenes, write_nuscenes};
pub use pcd::{parse_pcd, read_pcd, write_pcd};
pub use rings::{LaserTable, rings_from_order};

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
    /// Reflectance normalized to 0–1 (the file's value divided by [`Cloud::intensity_scale`];
    /// 0 when absent).
    pub intensity: f32,
    /// Laser index ordered by elevation, 0 = lowest beam.
    pub ring: u16,
}

/// Where the ring indices of a cloud came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RingSource {
    /// A ring field of the file.
    #[default]
    File,
    /// The file order: one laser after another, one azimuth turn each ([`rings_from_order`]).
    ScanOrder,
    /// The elevation angle, nearest laser of a [`LaserTable`].
    Elevation,
}

impl RingSource {
    /// Words for reports.
    pub fn describe(self) -> &'static str {
        match self {
            RingSource::File => "from file",
            RingSource::ScanOrder => "from scan order",
            RingSource::Elevation => "from elevation",
        }
    }
}

/// A scan: its points and what the reader skipped, guessed or ignored.
#[derive(Debug, Clone)]
pub struct Cloud {
    /// Valid points.
    pub points: Vec<Point>,
    /// Records skipped because a coordinate was NaN or infinite.
    pub skipped_nan: usize,
    /// Where the rings came from.
    pub ring_source: RingSource,
    /// What the file's intensities were divided by: 1 (0–1 files such as KITTI), 255 (0–255:
    /// nuScenes, most PCD) or 65 535 (16-bit).
    pub intensity_scale: f32,
    /// Format the file was read as.
    pub format: Format,
    /// Bytes (binary) or lines (ASCII) after the last record that the header's point count
    /// leaves out, ignored.
    pub ignored_tail: usize,
}

impl Cloud {
    /// An empty cloud read as `format`.
    pub fn new(format: Format) -> Self {
        Cloud {
            points: Vec::new(),
            skipped_nan: 0,
            ring_source: RingSource::File,
            intensity_scale: 1.0,
            format,
            ignored_tail: 0,
        }
    }

    /// Number of rings: the highest ring index + 1 (a laser that returned nothing below the
    /// highest still counts, as the file numbers it).
    pub fn ring_count(&self) -> usize {
        self.points
            .iter()
            .filter(|p| p.ring != NO_RING)
            .map(|p| p.ring as usize + 1)
            .max()
            .unwrap_or(0)
    }

    /// One line for reports: points, skips, rings, intensity scale, ignored tail.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "{} points as {} ({} NaN skipped, {} rings {}, intensity 0–{})",
            self.points.len(),
            self.format.describe(),
            self.skipped_nan,
            self.ring_count(),
            self.ring_source.describe(),
            self.intensity_scale
        );
        if self.ignored_tail > 0 {
            s += &format!(
                ", {} {} after the last record ignored",
                self.ignored_tail,
                if self.format == Format::Csv || self.format == Format::PcdAscii {
                    "lines"
                } else {
                    "bytes"
                }
            );
        }
        s
    }

    /// Divide intensities by their scale (1, 255 or 65 535, from the largest value) so that
    /// they lie in 0–1, and record it.
    pub(crate) fn normalize_intensity(&mut self) {
        let max = self
            .points
            .iter()
            .map(|p| p.intensity)
            .filter(|v| v.is_finite())
            .fold(0f32, f32::max);
        let scale = if max <= 1.0 {
            1.0
        } else if max <= 255.0 {
            255.0
        } else {
            65535.0
        };
        if scale != 1.0 {
            for p in &mut self.points {
                p.intensity /= scale;
            }
        }
        self.intensity_scale = scale;
    }
}

/// Point-cloud file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// KITTI velodyne `.bin`: 4 little-endian f32 a point (x, y, z, reflectance 0–1).
    Kitti,
    /// nuScenes `.pcd.bin`: 5 little-endian f32 a point (x right, y forward, z, intensity 0–255,
    /// ring).
    Nuscenes,
    /// PCD (`DATA ascii`, `binary` or `binary_compressed`; the reader tells them apart).
    Pcd,
    /// PCD read with `DATA ascii` (set by the reader).
    PcdAscii,
    /// CSV `x,y,z[,intensity][,ring]`.
    Csv,
}

impl Format {
    /// The format a file name implies: `.pcd.bin` nuScenes, `.bin` KITTI, `.pcd`, `.csv`.
    pub fn from_path(path: &Path) -> Option<Format> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".pcd.bin") {
            Some(Format::Nuscenes)
        } else if name.ends_with(".bin") {
            Some(Format::Kitti)
        } else if name.ends_with(".pcd") {
            Some(Format::Pcd)
        } else if name.ends_with(".csv") {
            Some(Format::Csv)
        } else {
            None
        }
    }

    /// Parse a `--format` name: `kitti`, `nuscenes`, `pcd`, `csv`.
    pub fn parse(name: &str) -> Option<Format> {
        match name.to_ascii_lowercase().as_str() {
            "kitti" => Some(Format::Kitti),
            "nuscenes" => Some(Format::Nuscenes),
            "pcd" => Some(Format::Pcd),
            "csv" => Some(Format::Csv),
            _ => None,
        }
    }

    /// Words for reports and errors.
    pub fn describe(self) -> &'static str {
        match self {
            Format::Kitti => "KITTI .bin (4 float32 a point)",
            Format::Nuscenes => "nuScenes .pcd.bin (5 float32 a point)",
            Format::Pcd => "PCD",
            Format::PcdAscii => "PCD ascii",
            Format::Csv => "CSV",
        }
    }
}

fn finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    Ok(std::fs::read(path).at(path)?)
}

/// Write `bytes` to `path` atomically ([`curb_fs::write_atomic`]: temp file, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(curb_fs::write_atomic(path, bytes)?)
}

/// Read a scan as `format`, or by its name when `None` (see [`Format::from_path`]). Rings the
/// file lacks come from the file order when it holds one laser after another, else from the
/// elevation with `table`.
pub fn read_cloud_as(path: &Path, format: Option<Format>, table: &LaserTable) -> Result<Cloud> {
    match format.or_else(|| Format::from_path(path)) {
        Some(Format::Kitti) => read_kitti(path, table),
        Some(Format::Nuscenes) => read_nuscenes(path),
        Some(Format::Pcd | Format::PcdAscii) => read_pcd(path, table),
        Some(Format::Csv) => read_csv(path, table),
        None => Err(Error::format(
            path,
            0,
            "unknown point-cloud format (expected .bin, .pcd.bin, .pcd or .csv, or say --format)",
        )),
    }
}

/// Read a scan by its name (see [`read_cloud_as`]).
pub fn read_cloud(path: &Path, table: &LaserTable) -> Result<Cloud> {
    read_cloud_as(path, None, table)
}

/// True when `path` has a point-cloud extension this crate reads.
pub fn is_cloud_file(path: &Path) -> bool {
    Format::from_path(path).is_some()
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
                intensity: i as f32 / 64.0,
                ring: 0,
            }
        })
        .collect();
    t.assign_rings(&mut v);
    v
}
