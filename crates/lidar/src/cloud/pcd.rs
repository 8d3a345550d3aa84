//! PCD v0.7 point clouds (`VERSION 0.7` or `.7`), `DATA ascii`, `binary` and
//! `binary_compressed` (LZF); padding fields (`_`) and `COUNT` > 1 are skipped by their size.
use std::path::Path;

use super::fields::{Col, check_xyz, col_of, empty_point, finish, parse_num, set_field};
use super::{Cloud, Format, LaserTable, Point, finite, lzf, read_bytes, write_atomic};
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

/// Read a PCD file (`DATA ascii`, `binary` or `binary_compressed`). Fields `x`, `y`, `z` are
/// required; `intensity` and `ring` are used when present, any other field (padding `_`,
/// normals, `COUNT` > 1) is skipped by its size. The point count is POINTS (else
/// WIDTH×HEIGHT): a body holding more is read that far and the rest ignored (counted in
/// [`Cloud::ignored_tail`]); one holding less is refused.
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
    for f in fields.iter().filter(|f| f.col != Col::Other) {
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
    let mut cloud = Cloud::new(Format::Pcd);
    match data.as_str() {
        "ascii" => {
            cloud.format = Format::PcdAscii;
            let text = String::from_utf8_lossy(&b[pos..]);
            let want: usize = fields.iter().map(|f| f.count).sum();
            let mut records = 0usize;
            for (i, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                if n.is_some_and(|n| records >= n) {
                    cloud.ignored_tail += 1;
                    continue;
                }
                records += 1;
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
            if let Some(n) = n
                && records != n
            {
                return Err(Error::format(
                    path,
                    0,
                    format!(
                        "read as PCD ascii: POINTS says {n} but the file has {records} records"
                    ),
                ));
            }
        }
        "binary" | "binary_compressed" => {
            let rec: usize = fields.iter().map(|f| f.size * f.count).sum();
            let n = n.ok_or_else(|| {
                Error::format(path, line_no, "binary PCD needs POINTS or WIDTH×HEIGHT")
            })?;
            let what = format!("PCD {data}");
            let body = &b[pos..];
            let size_err = |bytes: usize| Error::Truncated {
                path: path.to_path_buf(),
                format: if data == "binary" {
                    "PCD binary"
                } else {
                    "PCD binary_compressed"
                },
                record: bytes / rec.max(1),
                bytes,
                record_size: rec,
            };
            // binary: records one after another; binary_compressed: LZF of the fields one
            // after another (all x, then all y, …), behind two u32 sizes.
            let (bytes, soa) = if data == "binary" {
                if body.len() < n * rec {
                    return Err(size_err(body.len()));
                }
                cloud.ignored_tail = body.len() - n * rec;
                (std::borrow::Cow::Borrowed(&body[..n * rec]), false)
            } else {
                if body.len() < 8 {
                    return Err(Error::format(
                        path,
                        line_no,
                        format!("read as {what}: no compressed and uncompressed sizes after DATA"),
                    ));
                }
                let u32_at = |o: usize| {
                    u32::from_le_bytes([body[o], body[o + 1], body[o + 2], body[o + 3]]) as usize
                };
                let (csize, usize_) = (u32_at(0), u32_at(4));
                if body.len() < 8 + csize {
                    return Err(Error::format(
                        path,
                        line_no,
                        format!(
                            "read as {what}: compressed size {csize} but only {} bytes follow",
                            body.len() - 8
                        ),
                    ));
                }
                if usize_ < n * rec {
                    return Err(size_err(usize_));
                }
                cloud.ignored_tail = body.len() - 8 - csize;
                let raw = lzf::decompress(&body[8..8 + csize], usize_)
                    .map_err(|e| Error::format(path, line_no, format!("read as {what}: {e}")))?;
                (std::borrow::Cow::Owned(raw), true)
            };
            // Byte offset of field k of point i.
            let mut offs = Vec::with_capacity(fields.len());
            let mut o = 0usize;
            for f in &fields {
                offs.push(o);
                o += if soa {
                    n * f.size * f.count
                } else {
                    f.size * f.count
                };
            }
            cloud.points.reserve(n);
            for i in 0..n {
                let mut p = empty_point();
                for (f, &base) in fields.iter().zip(&offs) {
                    if f.col != Col::Other {
                        let at = if soa {
                            base + i * f.size * f.count
                        } else {
                            i * rec + base
                        };
                        set_field(&mut p, f.col, pcd_value(&bytes[at..at + f.size], f));
                    }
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
                format!("unsupported PCD DATA {other:?} (ascii, binary or binary_compressed)"),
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
            assert_eq!(c.ring_source, crate::cloud::RingSource::File);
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

    /// The layout of the real HDL-32E and VLP-16 files: `VERSION .7`, 1-byte padding fields
    /// named `_` (COUNT 4 and 10), intensity 0–255, ring u16, and a body longer than POINTS.
    fn padded(binary_compressed: bool, tail: usize) -> (Vec<u8>, Vec<Point>) {
        let v: Vec<Point> = pts()
            .into_iter()
            .map(|mut p| {
                p.intensity = (p.ring % 200) as f32 + 3.0;
                p
            })
            .collect();
        let n = v.len();
        let head = format!(
            "# .PCD v0.7\nVERSION .7\nFIELDS x y z _ intensity ring _\nSIZE 4 4 4 1 4 2 1\nTYPE F F F U F U U\nCOUNT 1 1 1 4 1 1 10\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
            if binary_compressed {
                "binary_compressed"
            } else {
                "binary"
            }
        );
        let mut b = head.into_bytes();
        let fields: Vec<Vec<u8>> = vec![
            v.iter().flat_map(|p| p.x.to_le_bytes()).collect(),
            v.iter().flat_map(|p| p.y.to_le_bytes()).collect(),
            v.iter().flat_map(|p| p.z.to_le_bytes()).collect(),
            v.iter().flat_map(|_| [0xAAu8; 4]).collect(),
            v.iter().flat_map(|p| p.intensity.to_le_bytes()).collect(),
            v.iter().flat_map(|p| p.ring.to_le_bytes()).collect(),
            v.iter().flat_map(|_| [0x55u8; 10]).collect(),
        ];
        let widths = [4, 4, 4, 4, 4, 2, 10];
        if binary_compressed {
            let raw: Vec<u8> = fields.concat();
            let c = lzf::literal_only(&raw);
            b.extend_from_slice(&(c.len() as u32).to_le_bytes());
            b.extend_from_slice(&(raw.len() as u32).to_le_bytes());
            b.extend_from_slice(&c);
        } else {
            for i in 0..n {
                for (f, w) in fields.iter().zip(widths) {
                    b.extend_from_slice(&f[i * w..(i + 1) * w]);
                }
            }
        }
        b.extend(std::iter::repeat_n(0x7Fu8, tail));
        (b, v)
    }

    #[test]
    fn pcd_padding_count_and_long_body_read_by_points() {
        for compressed in [false, true] {
            let (b, v) = padded(compressed, 3880);
            let c = parse_pcd(Path::new("p.pcd"), &b, &LaserTable::hdl64e()).unwrap();
            assert_eq!(c.points.len(), v.len(), "compressed={compressed}");
            assert_eq!(c.ignored_tail, 3880);
            assert_eq!(c.intensity_scale, 255.0);
            assert_eq!(c.ring_source, crate::cloud::RingSource::File);
            for (a, e) in c.points.iter().zip(&v) {
                assert_eq!((a.x, a.y, a.z, a.ring), (e.x, e.y, e.z, e.ring));
                assert!((a.intensity - e.intensity / 255.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn pcd_compressed_bad_stream_and_short_body_are_refused() {
        let (mut b, _) = padded(true, 0);
        let at = b
            .windows(18)
            .position(|w| w == b"binary_compressed\n")
            .unwrap()
            + 18
            + 8;
        b[at] = 0xFF; // a back reference before the first output byte
        let e = parse_pcd(Path::new("q.pcd"), &b, &LaserTable::hdl64e()).unwrap_err();
        assert!(e.to_string().contains("binary_compressed"), "{e}");
        let (b, _) = padded(false, 0);
        let e =
            parse_pcd(Path::new("q.pcd"), &b[..b.len() - 3], &LaserTable::hdl64e()).unwrap_err();
        assert!(e.to_string().contains("read as PCD binary"), "{e}");
    }

    #[test]
    fn pcd_ascii_extra_lines_beyond_points_ignored() {
        let text = "VERSION .7\nFIELDS x y z _\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 2\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3 0 0\n4 5 6 0 0\n7 8 9 0 0\n";
        let c = parse_pcd(Path::new("a.pcd"), text.as_bytes(), &LaserTable::hdl64e()).unwrap();
        assert_eq!(c.points.len(), 2);
        assert_eq!(c.ignored_tail, 1);
        assert_eq!((c.points[1].x, c.points[1].z), (4.0, 6.0));
    }
}
