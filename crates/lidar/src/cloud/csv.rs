//! CSV point clouds: `x,y,z[,intensity][,ring]`, with or without a header.
use std::path::Path;

use curb_fs::AtPath;

use super::fields::{Col, check_xyz, col_of, empty_point, finish, parse_num, set_field};
use super::{Cloud, Format, LaserTable, Point, finite, write_atomic};
use crate::error::{Error, Result};

/// Read a CSV point cloud: columns `x,y,z[,intensity][,ring]`, with a header naming them (any
/// order, extra columns ignored) or without one (that positional order). An empty cell or `nan`
/// in x, y or z skips the record and counts it.
pub fn read_csv(path: &Path, table: &LaserTable) -> Result<Cloud> {
    let text = std::fs::read_to_string(path).at(path)?;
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
    let mut cloud = Cloud::new(Format::Csv);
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

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::cloud::test_points as pts;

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
