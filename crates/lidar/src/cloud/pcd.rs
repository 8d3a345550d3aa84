//! PCD v0.7 point clouds, `DATA ascii` and `DATA binary`.
use std::path::Path;

use super::fields::{Col, check_xyz, col_of, empty_point, finish, parse_num, set_field};
use super::{Cloud, LaserTable, Point, finite, read_bytes, write_atomic};
use crate::error::{Error, Result};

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

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::test_points as pts;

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
}
