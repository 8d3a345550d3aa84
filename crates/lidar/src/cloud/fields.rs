//! Column handling shared by the PCD and CSV readers: field names, numbers, the ring fallback.
use std::path::Path;

use super::{Cloud, LaserTable, NO_RING, Point, RingSource};
use crate::error::{Error, Result};

/// Which point fields a PCD or CSV column carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Col {
    X,
    Y,
    Z,
    Intensity,
    Ring,
    Other,
}

pub(super) fn col_of(name: &str) -> Col {
    match name.trim().to_ascii_lowercase().as_str() {
        "x" => Col::X,
        "y" => Col::Y,
        "z" => Col::Z,
        "intensity" | "i" | "reflectance" | "remission" => Col::Intensity,
        "ring" | "laser" | "laser_id" | "ring_index" => Col::Ring,
        _ => Col::Other,
    }
}

pub(super) fn check_xyz(path: &Path, line: usize, cols: &[Col]) -> Result<()> {
    for (c, n) in [(Col::X, "x"), (Col::Y, "y"), (Col::Z, "z")] {
        if !cols.contains(&c) {
            return Err(Error::format(path, line, format!("no `{n}` field")));
        }
    }
    Ok(())
}

pub(super) fn set_field(p: &mut Point, c: Col, v: f64) {
    match c {
        Col::X => p.x = v as f32,
        Col::Y => p.y = v as f32,
        Col::Z => p.z = v as f32,
        Col::Intensity => p.intensity = v as f32,
        Col::Ring => {
            p.ring = if v.is_finite() && v >= 0.0 {
                v as u16
            } else {
                NO_RING
            }
        }
        Col::Other => {}
    }
}

pub(super) fn empty_point() -> Point {
    Point {
        x: f32::NAN,
        y: f32::NAN,
        z: f32::NAN,
        intensity: 0.0,
        ring: NO_RING,
    }
}

/// Rings from the file when every point has one, else from the elevation; intensities
/// normalized.
pub(super) fn finish(mut cloud: Cloud, has_ring: bool, table: &LaserTable) -> Cloud {
    if has_ring && cloud.points.iter().all(|p| p.ring != NO_RING) {
        cloud.ring_source = RingSource::File;
    } else {
        table.assign_rings(&mut cloud.points);
        cloud.ring_source = RingSource::Elevation;
    }
    cloud.normalize_intensity();
    cloud
}

pub(super) fn parse_num(path: &Path, line: usize, field: &str, tok: &str) -> Result<f64> {
    let t = tok.trim();
    match t.to_ascii_lowercase().as_str() {
        "nan" | "-nan" => return Ok(f64::NAN),
        "inf" | "+inf" | "-inf" => return Ok(f64::INFINITY),
        _ => {}
    }
    t.parse::<f64>().map_err(|_| Error::Parse {
        path: path.to_path_buf(),
        line,
        field: field.to_string(),
        value: t.to_string(),
    })
}
