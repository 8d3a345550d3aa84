//! Point clouds: KITTI velodyne `.bin`, PCD (ASCII and binary) and CSV readers and writers, and
//! ring recovery from the elevation angle with a laser table (HDL-64E by default).
use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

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

/// Elevation angles of the lasers (degrees above horizontal), used to recover ring indices.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserTable {
    /// Elevation per ring, degrees, ascending (ring 0 = lowest beam).
    pub elevation_deg: Vec<f64>,
}

impl LaserTable {
    /// Velodyne HDL-64E: upper block +2.0° … −8.33° (32 lasers), lower block −8.83° … −24.33°
    /// (32 lasers), equally spaced within a block (the nominal data-sheet layout).
    pub fn hdl64e() -> Self {
        let mut e: Vec<f64> = (0..32)
            .map(|i| 2.0 - i as f64 * (10.33 / 31.0))
            .chain((0..32).map(|i| -8.83 - i as f64 * (15.5 / 31.0)))
            .collect();
        e.sort_by(f64::total_cmp);
        LaserTable { elevation_deg: e }
    }

    /// A table with `n` lasers equally spaced from `lo_deg` to `hi_deg` (for small test sensors).
    pub fn uniform(n: usize, lo_deg: f64, hi_deg: f64) -> Self {
        let n = n.max(1);
        let step = if n > 1 {
            (hi_deg - lo_deg) / (n - 1) as f64
        } else {
            0.0
        };
        LaserTable {
            elevation_deg: (0..n).map(|i| lo_deg + step * i as f64).collect(),
        }
    }

    /// Parse a table from text: one elevation in degrees per line or comma-separated.
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let mut e = Vec::new();
        for (i, line) in text.lines().enumerate() {
            for tok in line
                .split([',', ' ', '\t'])
                .filter(|t| !t.trim().is_empty())
            {
                let v: f64 = tok.trim().parse().map_err(|_| Error::Parse {
                    path: path.to_path_buf(),
                    line: i + 1,
                    field: "elevation_deg".into(),
                    value: tok.to_string(),
                })?;
                e.push(v);
            }
        }
        if e.is_empty() {
            return Err(Error::format(path, 0, "laser table has no angles"));
        }
        e.sort_by(f64::total_cmp);
        Ok(LaserTable { elevation_deg: e })
    }

    /// Number of lasers.
    pub fn len(&self) -> usize {
        self.elevation_deg.len()
    }

    /// True when the table is empty.
    pub fn is_empty(&self) -> bool {
        self.elevation_deg.is_empty()
    }

    /// Ring of the laser whose elevation is nearest to the point's elevation angle.
    pub fn ring_of(&self, p: &Point) -> u16 {
        let r = ((p.x as f64).powi(2) + (p.y as f64).powi(2)).sqrt();
        let el = (p.z as f64).atan2(r).to_degrees();
        let e = &self.elevation_deg;
        let i = e.partition_point(|&v| v < el);
        let best = if i == 0 {
            0
        } else if i >= e.len() {
            e.len() - 1
        } else if (e[i] - el).abs() < (el - e[i - 1]).abs() {
            i
        } else {
            i - 1
        };
        best as u16
    }

    /// Fill every point's ring from its elevation angle (overwrites existing rings).
    pub fn assign_rings(&self, points: &mut [Point]) {
        for p in points {
            p.ring = self.ring_of(p);
        }
    }
}

impl Default for LaserTable {
    fn default() -> Self {
        Self::hdl64e()
    }
}

fn finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Read a KITTI velodyne `.bin` (little-endian f32 x, y, z, intensity per record). Rings are not
/// stored in the format; they are recovered from `table`.
pub fn read_kitti(path: &Path, table: &LaserTable) -> Result<Cloud> {
    let b = read_bytes(path)?;
    parse_kitti(path, &b, table)
}

/// Parse KITTI `.bin` bytes (see [`read_kitti`]); `path` is only used in errors.
pub fn parse_kitti(path: &Path, b: &[u8], table: &LaserTable) -> Result<Cloud> {
    if !b.len().is_multiple_of(16) {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            record: b.len() / 16,
            bytes: b.len(),
            record_size: 16,
        });
    }
    let mut cloud = Cloud {
        points: Vec::with_capacity(b.len() / 16),
        ..Cloud::default()
    };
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
    table.assign_rings(&mut cloud.points);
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

/// Which point fields a PCD or CSV column carries.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Col {
    X,
    Y,
    Z,
    Intensity,
    Ring,
    Other,
}

fn col_of(name: &str) -> Col {
    match name.trim().to_ascii_lowercase().as_str() {
        "x" => Col::X,
        "y" => Col::Y,
        "z" => Col::Z,
        "intensity" | "i" | "reflectance" | "remission" => Col::Intensity,
        "ring" | "laser" | "laser_id" | "ring_index" => Col::Ring,
        _ => Col::Other,
    }
}

fn check_xyz(path: &Path, line: usize, cols: &[Col]) -> Result<()> {
    for (c, n) in [(Col::X, "x"), (Col::Y, "y"), (Col::Z, "z")] {
        if !cols.contains(&c) {
            return Err(Error::format(path, line, format!("no `{n}` field")));
        }
    }
    Ok(())
}

fn set_field(p: &mut Point, c: Col, v: f64) {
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

fn empty_point() -> Point {
    Point {
        x: f32::NAN,
        y: f32::NAN,
        z: f32::NAN,
        intensity: 0.0,
        ring: NO_RING,
    }
}

fn finish(mut cloud: Cloud, has_ring: bool, table: &LaserTable) -> Cloud {
    cloud.ring_from_file = has_ring && cloud.points.iter().all(|p| p.ring != NO_RING);
    if !cloud.ring_from_file {
        table.assign_rings(&mut cloud.points);
    }
    cloud
}

fn parse_num(path: &Path, line: usize, field: &str, tok: &str) -> Result<f64> {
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

/// Read a CSV point cloud: columns `x,y,z[,intensity][,ring]`, with a header naming them (any
/// order, extra columns ignored) or without one (that positional order). An empty cell or `nan`
/// in x, y or z skips the record and counts it.
pub fn read_csv(path: &Path, table: &LaserTable) -> Result<Cloud> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_csv(path, &text, table)
}

/// Parse CSV text (see [`read_csv`]); `path` is only used in errors.
pub fn parse_csv(path: &Path, text: &str, table: &LaserTable) -> Result<Cloud> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .peekable();
    let (cols, names): (Vec<Col>, Vec<String>) = match lines.peek() {
        Some((_, first))
            if first.split(',').any(|t| {
                t.trim().parse::<f64>().is_err()
                    && !t.trim().is_empty()
                    && !t.trim().eq_ignore_ascii_case("nan")
            }) =>
        {
            let names: Vec<String> = first.split(',').map(|t| t.trim().to_string()).collect();
            let cols = names.iter().map(|n| col_of(n)).collect::<Vec<_>>();
            check_xyz(path, 1, &cols)?;
            lines.next();
            (cols, names)
        }
        Some((_, first)) => {
            let n = first.split(',').count();
            if !(3..=5).contains(&n) {
                return Err(Error::FieldCount {
                    path: path.to_path_buf(),
                    line: 1,
                    expected: 3,
                    found: n,
                });
            }
            let all = [Col::X, Col::Y, Col::Z, Col::Intensity, Col::Ring];
            let nm = ["x", "y", "z", "intensity", "ring"];
            (
                all[..n].to_vec(),
                nm[..n].iter().map(|s| s.to_string()).collect(),
            )
        }
        None => (
            vec![Col::X, Col::Y, Col::Z],
            vec!["x".into(), "y".into(), "z".into()],
        ),
    };
    let has_ring = cols.contains(&Col::Ring);
    let mut cloud = Cloud::default();
    for (i, line) in lines {
        let toks: Vec<&str> = line.split(',').collect();
        if toks.len() != cols.len() {
            return Err(Error::FieldCount {
                path: path.to_path_buf(),
                line: i + 1,
                expected: cols.len(),
                found: toks.len(),
            });
        }
        let mut p = empty_point();
        for ((c, tok), name) in cols.iter().zip(&toks).zip(&names) {
            if *c == Col::Other {
                continue;
            }
            let v = if tok.trim().is_empty() {
                f64::NAN
            } else {
                parse_num(path, i + 1, name, tok)?
            };
            set_field(&mut p, *c, v);
        }
        if finite(&p) {
            cloud.points.push(p);
        } else {
            cloud.skipped_nan += 1;
        }
    }
    Ok(finish(cloud, has_ring, table))
}

/// Write points as CSV `x,y,z,intensity,ring` with a header.
pub fn write_csv(path: &Path, points: &[Point]) -> Result<()> {
    let mut s = String::with_capacity(points.len() * 40);
    s.push_str("x,y,z,intensity,ring\n");
    for p in points {
        s.push_str(&format!(
            "{},{},{},{},{}\n",
            p.x, p.y, p.z, p.intensity, p.ring
        ));
    }
    write_atomic(path, s.as_bytes())
}

#[derive(Debug, Clone)]
struct PcdField {
    col: Col,
    size: usize,
    kind: u8,
    count: usize,
}

fn pcd_value(b: &[u8], f: &PcdField) -> f64 {
    match (f.kind, f.size) {
        (b'F', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        (b'F', 8) => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        (b'U', 1) => b[0] as f64,
        (b'U', 2) => u16::from_le_bytes([b[0], b[1]]) as f64,
        (b'U', 4) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        (b'I', 1) => b[0] as i8 as f64,
        (b'I', 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
        (b'I', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => f64::NAN,
    }
}

/// Read a PCD file (`DATA ascii` or `DATA binary`; `binary_compressed` is rejected). Fields `x`,
/// `y`, `z` are required; `intensity` and `ring` are used when present.
pub fn read_pcd(path: &Path, table: &LaserTable) -> Result<Cloud> {
    let b = read_bytes(path)?;
    parse_pcd(path, &b, table)
}

/// Parse PCD bytes (see [`read_pcd`]); `path` is only used in errors.
pub fn parse_pcd(path: &Path, b: &[u8], table: &LaserTable) -> Result<Cloud> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let (mut names, mut sizes, mut types, mut counts) = (vec![], vec![], vec![], vec![]);
    let mut points_n: Option<usize> = None;
    let (mut width, mut height) = (None::<usize>, None::<usize>);
    let data;
    loop {
        if pos >= b.len() {
            return Err(Error::format(path, line_no, "PCD header has no DATA line"));
        }
        let end = b[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map_or(b.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&b[pos..end]).trim().to_string();
        pos = (end + 1).min(b.len());
        line_no += 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<String> = it.map(|s| s.to_string()).collect();
        let num = |s: &String| -> Result<usize> {
            s.parse::<usize>()
                .map_err(|_| Error::format(path, line_no, format!("{key}: bad number {s:?}")))
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => names = rest,
            "SIZE" => sizes = rest.iter().map(num).collect::<Result<_>>()?,
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|s| s.bytes().next().unwrap_or(b'?'))
                    .collect()
            }
            "COUNT" => counts = rest.iter().map(num).collect::<Result<_>>()?,
            "WIDTH" => width = rest.first().map(num).transpose()?,
            "HEIGHT" => height = rest.first().map(num).transpose()?,
            "POINTS" => points_n = rest.first().map(num).transpose()?,
            "DATA" => {
                data = rest
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                break;
            }
            other => {
                return Err(Error::format(
                    path,
                    line_no,
                    format!("unknown PCD header key {other:?}"),
                ));
            }
        }
    }
    if counts.is_empty() {
        counts = vec![1; names.len()];
    }
    if names.is_empty()
        || sizes.len() != names.len()
        || types.len() != names.len()
        || counts.len() != names.len()
    {
        return Err(Error::format(
            path,
            line_no,
            format!(
                "PCD header: FIELDS ({}), SIZE ({}), TYPE ({}) and COUNT ({}) must have the same length",
                names.len(),
                sizes.len(),
                types.len(),
                counts.len()
            ),
        ));
    }
    let fields: Vec<PcdField> = (0..names.len())
        .map(|i| PcdField {
            col: col_of(&names[i]),
            size: sizes[i],
            kind: types[i].to_ascii_uppercase(),
            count: counts[i].max(1),
        })
        .collect();
    let cols: Vec<Col> = fields.iter().map(|f| f.col).collect();
    check_xyz(path, line_no, &cols)?;
    for f in &fields {
        let ok = matches!(
            (f.kind, f.size),
            (b'F', 4) | (b'F', 8) | (b'U' | b'I', 1 | 2 | 4)
        );
        if !ok {
            return Err(Error::format(
                path,
                line_no,
                format!("unsupported PCD field type {}{}", f.kind as char, f.size),
            ));
        }
    }
    let n = points_n.or(match (width, height) {
        (Some(w), Some(h)) => Some(w * h),
        _ => None,
    });
    let has_ring = cols.contains(&Col::Ring);
    let mut cloud = Cloud::default();
    match data.as_str() {
        "ascii" => {
            let text = String::from_utf8_lossy(&b[pos..]);
            let want: usize = fields.iter().map(|f| f.count).sum();
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                let toks: Vec<&str> = line.split_whitespace().collect();
                let ln = line_no + i + 1;
                if toks.len() != want {
                    return Err(Error::FieldCount {
                        path: path.to_path_buf(),
                        line: ln,
                        expected: want,
                        found: toks.len(),
                    });
                }
                let mut p = empty_point();
                let mut t = 0;
                for (f, name) in fields.iter().zip(&names) {
                    if f.col != Col::Other {
                        let v = parse_num(path, ln, name, toks[t])?;
                        set_field(&mut p, f.col, v);
                    }
                    t += f.count;
                }
                if finite(&p) {
                    cloud.points.push(p);
                } else {
                    cloud.skipped_nan += 1;
                }
            }
            if let Some(n) = n {
                let got = cloud.points.len() + cloud.skipped_nan;
                if got != n {
                    return Err(Error::format(
                        path,
                        0,
                        format!("POINTS says {n} but the file has {got} records"),
                    ));
                }
            }
        }
        "binary" => {
            let rec: usize = fields.iter().map(|f| f.size * f.count).sum();
            let body = &b[pos..];
            let n = n.ok_or_else(|| {
                Error::format(path, line_no, "binary PCD needs POINTS or WIDTH×HEIGHT")
            })?;
            if body.len() < n * rec {
                return Err(Error::Truncated {
                    path: path.to_path_buf(),
                    record: body.len() / rec.max(1),
                    bytes: body.len(),
                    record_size: rec,
                });
            }
            cloud.points.reserve(n);
            for r in body[..n * rec].chunks_exact(rec) {
                let mut p = empty_point();
                let mut o = 0;
                for f in &fields {
                    if f.col != Col::Other {
                        set_field(&mut p, f.col, pcd_value(&r[o..o + f.size], f));
                    }
                    o += f.size * f.count;
                }
                if finite(&p) {
                    cloud.points.push(p);
                } else {
                    cloud.skipped_nan += 1;
                }
            }
        }
        other => {
            return Err(Error::format(
                path,
                line_no,
                format!("unsupported PCD DATA {other:?} (ascii or binary)"),
            ));
        }
    }
    Ok(finish(cloud, has_ring, table))
}

/// Write points as PCD v0.7 with fields `x y z intensity ring` (F4 F4 F4 F4 U2), ASCII or binary.
pub fn write_pcd(path: &Path, points: &[Point], binary: bool) -> Result<()> {
    let n = points.len();
    let mut b = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        if binary { "binary" } else { "ascii" }
    )
    .into_bytes();
    for p in points {
        if binary {
            for v in [p.x, p.y, p.z, p.intensity] {
                b.extend_from_slice(&v.to_le_bytes());
            }
            b.extend_from_slice(&p.ring.to_le_bytes());
        } else {
            b.extend_from_slice(
                format!("{} {} {} {} {}\n", p.x, p.y, p.z, p.intensity, p.ring).as_bytes(),
            );
        }
    }
    write_atomic(path, &b)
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

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn pts() -> Vec<Point> {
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

    #[test]
    fn hdl64e_table_spans_the_datasheet_range() {
        let t = LaserTable::hdl64e();
        assert_eq!(t.len(), 64);
        assert!((t.elevation_deg[0] + 24.33).abs() < 1e-9);
        assert!((t.elevation_deg[63] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn ring_recovered_from_elevation() {
        let t = LaserTable::hdl64e();
        for (ring, &e) in t.elevation_deg.iter().enumerate() {
            let el = e.to_radians();
            let p = Point {
                x: (20.0 * el.cos()) as f32,
                y: 0.0,
                z: (20.0 * el.sin()) as f32,
                intensity: 0.0,
                ring: NO_RING,
            };
            assert_eq!(t.ring_of(&p) as usize, ring);
        }
    }

    #[test]
    fn kitti_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.bin");
        let v = pts();
        write_kitti(&p, &v).unwrap();
        let c = read_kitti(&p, &LaserTable::hdl64e()).unwrap();
        assert_eq!(c.points, v);
        assert!(!c.ring_from_file);
    }

    #[test]
    fn kitti_truncated_is_rejected() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.bin");
        std::fs::write(&p, [0u8; 16 * 3 + 7]).unwrap();
        let e = read_kitti(&p, &LaserTable::hdl64e()).unwrap_err();
        assert!(matches!(e, Error::Truncated { record: 3, .. }), "{e}");
        assert!(e.to_string().contains("truncated record 3"));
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

    #[test]
    fn pcd_ascii_and_binary_round_trip() {
        let d = tempfile::tempdir().unwrap();
        for bin in [false, true] {
            let p = d.path().join(format!("a{bin}.pcd"));
            let v = pts();
            write_pcd(&p, &v, bin).unwrap();
            let c = read_pcd(&p, &LaserTable::hdl64e()).unwrap();
            assert_eq!(c.points, v, "binary={bin}");
            assert!(c.ring_from_file);
        }
    }

    #[test]
    fn pcd_binary_truncated_and_bad_field_count() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.pcd");
        write_pcd(&p, &pts(), true).unwrap();
        let mut b = std::fs::read(&p).unwrap();
        b.truncate(b.len() - 5);
        std::fs::write(&p, &b).unwrap();
        assert!(matches!(
            read_pcd(&p, &LaserTable::hdl64e()),
            Err(Error::Truncated { .. })
        ));
        let text = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n1 2\n";
        let e = parse_pcd(Path::new("b.pcd"), text.as_bytes(), &LaserTable::hdl64e()).unwrap_err();
        assert!(
            matches!(
                e,
                Error::FieldCount {
                    line: 11,
                    expected: 3,
                    found: 2,
                    ..
                }
            ),
            "{e}"
        );
        let text = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n";
        assert!(parse_pcd(Path::new("c.pcd"), text.as_bytes(), &LaserTable::hdl64e()).is_err());
    }

    #[test]
    fn csv_round_trip_header_and_positional() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.csv");
        let v = pts();
        write_csv(&p, &v).unwrap();
        let c = read_csv(&p, &LaserTable::hdl64e()).unwrap();
        assert_eq!(c.points, v);
        let c = parse_csv(
            Path::new("p.csv"),
            "1,2,-1.7\n3,4,nan\n5,6,-1.6,7\n",
            &LaserTable::hdl64e(),
        );
        assert!(matches!(
            c,
            Err(Error::FieldCount {
                line: 3,
                expected: 3,
                found: 4,
                ..
            })
        ));
        let c = parse_csv(
            Path::new("p.csv"),
            "z,y,x,extra\n-1.7,2,1,a\n,4,3,b\n",
            &LaserTable::hdl64e(),
        )
        .unwrap();
        assert_eq!(c.points.len(), 1);
        assert_eq!(c.skipped_nan, 1);
        assert_eq!((c.points[0].x, c.points[0].z), (1.0, -1.7));
        let e = parse_csv(
            Path::new("p.csv"),
            "x,y,z\n1,2,abc\n",
            &LaserTable::hdl64e(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("p.csv:2: field `z`"), "{e}");
    }
}
