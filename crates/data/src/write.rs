//! Writing a walker-dataset v1 directory (`dataset.toml`, `camera.csv`, `leddar.csv`) exactly as
//! [`crate::Dataset::open`] reads it back.
//!
//! Both CSV writers always write the optional `session`, `timestamp_ms` and `split` columns; a
//! `None` becomes an empty cell, which the reader reads back as `None`. Distances are written in
//! Rust's shortest round-trip form (`f32` → text → the same `f32`), a no-echo channel as an empty
//! cell. Files are written to a temporary name and renamed into place by `finish()`, so a crash
//! never leaves a half-written CSV under the real name.
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use curb_fs::AtPath;

use crate::error::{Error, Result};
use crate::preprocess::N_CHANNELS;
use crate::read::{CAMERA_CSV, DATASET_TOML, LEDDAR_CSV, is_reserved_column};
use crate::spec::{CameraRecord, DatasetToml, LeddarRecord, Split};

/// Name of distance column `i` (0-based channel index): `d01` … `d16`.
pub fn distance_column(i: usize) -> String {
    format!("d{:02}", i + 1)
}

/// Name of amplitude column `i` (0-based channel index): `a01` … `a16`.
pub fn amplitude_column(i: usize) -> String {
    format!("a{:02}", i + 1)
}

/// The `split` cell text.
pub fn split_str(s: Split) -> &'static str {
    match s {
        Split::Train => "train",
        Split::Val => "val",
    }
}

/// Write `root/dataset.toml` (atomically: temp file, fsync, rename). Creates `root` if needed.
pub fn write_dataset_toml(root: &Path, meta: &DatasetToml) -> Result<()> {
    let path = root.join(DATASET_TOML);
    let text = toml::to_string_pretty(meta)
        .map_err(|e| Error::invalid(&path, 0, "dataset.toml", e.to_string()))?;
    std::fs::create_dir_all(root).at(root)?;
    write_atomic(&path, text.as_bytes())
}

/// Write `bytes` to `path` atomically ([`curb_fs::write_atomic`]: temp file, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(curb_fs::write_atomic(path, bytes)?)
}

/// A CSV being written under a temp name; renamed into place by `finish`.
struct AtomicCsv {
    path: PathBuf,
    tmp: PathBuf,
    w: csv::Writer<BufWriter<File>>,
    line: usize,
}

impl AtomicCsv {
    fn create(path: PathBuf, header: &[String]) -> Result<Self> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).at(dir)?;
        }
        let tmp = curb_fs::tmp_path(&path);
        let f = File::create(&tmp).at(&tmp)?;
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(BufWriter::new(f));
        w.write_record(header).map_err(|e| csv_err(&path, 1, e))?;
        Ok(AtomicCsv {
            path,
            tmp,
            w,
            line: 1,
        })
    }

    fn write(&mut self, row: &[String]) -> Result<()> {
        self.line += 1;
        self.w
            .write_record(row)
            .map_err(|e| csv_err(&self.path, self.line, e))
    }

    fn finish(self) -> Result<PathBuf> {
        let AtomicCsv { path, tmp, w, .. } = self;
        let buf = w
            .into_inner()
            .map_err(|e| curb_fs::IoError::new(&tmp, std::io::Error::other(e.to_string())))?;
        let f = buf
            .into_inner()
            .map_err(|e| curb_fs::IoError::new(&tmp, std::io::Error::other(e.to_string())))?;
        f.sync_all().at(&tmp)?;
        drop(f);
        std::fs::rename(&tmp, &path).at(&path)?;
        Ok(path)
    }
}

fn csv_err(path: &Path, line: usize, e: csv::Error) -> Error {
    curb_fs::IoError::new(path, std::io::Error::other(format!("line {line}: {e}"))).into()
}

fn check_tag_columns(path: &Path, tag_columns: &[String]) -> Result<()> {
    for (i, t) in tag_columns.iter().enumerate() {
        if t.trim().is_empty() || t.trim() != t {
            return Err(Error::invalid(
                path,
                1,
                t.as_str(),
                "a tag column name must be non-empty without surrounding spaces",
            ));
        }
        if is_reserved_column(t) {
            return Err(Error::invalid(
                path,
                1,
                t.as_str(),
                "this column name is reserved by the spec and cannot be a tag",
            ));
        }
        if tag_columns[..i].contains(t) {
            return Err(Error::invalid(path, 1, t.as_str(), "duplicated tag column"));
        }
    }
    Ok(())
}

fn tag_cells(
    path: &Path,
    line: usize,
    tag_columns: &[String],
    tags: &crate::spec::Tags,
    row: &mut Vec<String>,
) -> Result<()> {
    for k in tags.keys() {
        if !tag_columns.contains(k) {
            return Err(Error::invalid(
                path,
                line,
                k.as_str(),
                "tag not declared in the writer's tag columns",
            ));
        }
    }
    for t in tag_columns {
        let v = tags.get(t).cloned().unwrap_or_default();
        if v.trim() != v {
            return Err(Error::invalid(
                path,
                line,
                t.as_str(),
                "tag values must not start or end with spaces (the reader trims cells)",
            ));
        }
        row.push(v);
    }
    Ok(())
}

fn opt_cells(
    session: &Option<String>,
    ts: Option<i64>,
    split: Option<Split>,
    path: &Path,
    line: usize,
    row: &mut Vec<String>,
) -> Result<()> {
    let s = session.clone().unwrap_or_default();
    if s.trim() != s {
        return Err(Error::invalid(
            path,
            line,
            "session",
            "session must not start or end with spaces",
        ));
    }
    row.push(s);
    row.push(ts.map(|t| t.to_string()).unwrap_or_default());
    row.push(split.map(split_str).unwrap_or("").to_string());
    Ok(())
}

/// Streaming writer of `root/camera.csv`: `path,label,session,timestamp_ms,split,<tags…>`.
pub struct CameraCsvWriter {
    csv: AtomicCsv,
    tag_columns: Vec<String>,
}

impl CameraCsvWriter {
    /// Start `root/camera.csv` with the given tag columns (written after the spec columns).
    pub fn create(root: &Path, tag_columns: &[String]) -> Result<Self> {
        let path = root.join(CAMERA_CSV);
        check_tag_columns(&path, tag_columns)?;
        let mut header: Vec<String> = ["path", "label", "session", "timestamp_ms", "split"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        header.extend(tag_columns.iter().cloned());
        Ok(CameraCsvWriter {
            csv: AtomicCsv::create(path, &header)?,
            tag_columns: tag_columns.to_vec(),
        })
    }

    /// Append one row (`rec.line` is ignored; the reader numbers lines itself). The image path
    /// must be relative, without `..`, and use UTF-8.
    pub fn write(&mut self, rec: &CameraRecord) -> Result<()> {
        let line = self.csv.line + 1;
        let path = &self.csv.path;
        let p = rec
            .path
            .to_str()
            .ok_or_else(|| Error::invalid(path, line, "path", "image path is not valid UTF-8"))?;
        crate::read::check_relative_path(&rec.path)
            .map_err(|m| Error::invalid(path, line, "path", m))?;
        let mut row = vec![p.to_string(), rec.label.as_str().to_string()];
        opt_cells(
            &rec.session,
            rec.timestamp_ms,
            rec.split,
            path,
            line,
            &mut row,
        )?;
        tag_cells(path, line, &self.tag_columns, &rec.tags, &mut row)?;
        self.csv.write(&row)
    }

    /// Flush, fsync and rename into place; returns the final path.
    pub fn finish(self) -> Result<PathBuf> {
        self.csv.finish()
    }
}

/// Streaming writer of `root/leddar.csv`:
/// `label,session,timestamp_ms,split,d01..d16[,a01..a16],<tags…>`.
pub struct LeddarCsvWriter {
    csv: AtomicCsv,
    with_amplitudes: bool,
    tag_columns: Vec<String>,
}

impl LeddarCsvWriter {
    /// Start `root/leddar.csv`; `with_amplitudes` adds the `a01..a16` columns.
    pub fn create(root: &Path, with_amplitudes: bool, tag_columns: &[String]) -> Result<Self> {
        let path = root.join(LEDDAR_CSV);
        check_tag_columns(&path, tag_columns)?;
        let mut header: Vec<String> = ["label", "session", "timestamp_ms", "split"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        header.extend((0..N_CHANNELS).map(distance_column));
        if with_amplitudes {
            header.extend((0..N_CHANNELS).map(amplitude_column));
        }
        header.extend(tag_columns.iter().cloned());
        Ok(LeddarCsvWriter {
            csv: AtomicCsv::create(path, &header)?,
            with_amplitudes,
            tag_columns: tag_columns.to_vec(),
        })
    }

    /// Append one row (`rec.line` is ignored). Distances must be finite and ≥ 0 (`None` = no
    /// echo, an empty cell); amplitudes are written only if the writer has amplitude columns
    /// (a record without amplitudes then gets empty cells, read back as 0).
    pub fn write(&mut self, rec: &LeddarRecord) -> Result<()> {
        let line = self.csv.line + 1;
        let path = &self.csv.path;
        let mut row = vec![rec.label.as_str().to_string()];
        opt_cells(
            &rec.session,
            rec.timestamp_ms,
            rec.split,
            path,
            line,
            &mut row,
        )?;
        for (i, d) in rec.distances.iter().enumerate() {
            match d {
                None => row.push(String::new()),
                Some(v) if v.is_finite() && *v >= 0.0 => row.push(format!("{v}")),
                Some(v) => {
                    return Err(Error::invalid(
                        path,
                        line,
                        distance_column(i),
                        format!("distance must be finite and >= 0 metres, got {v}"),
                    ));
                }
            }
        }
        if self.with_amplitudes {
            match &rec.amplitudes {
                None => row.extend(std::iter::repeat_n(String::new(), N_CHANNELS)),
                Some(a) => {
                    for (i, v) in a.iter().enumerate() {
                        if !v.is_finite() {
                            return Err(Error::invalid(
                                path,
                                line,
                                amplitude_column(i),
                                format!("amplitude must be finite, got {v}"),
                            ));
                        }
                        row.push(format!("{v}"));
                    }
                }
            }
        }
        tag_cells(path, line, &self.tag_columns, &rec.tags, &mut row)?;
        self.csv.write(&row)
    }

    /// Flush, fsync and rename into place; returns the final path.
    pub fn finish(self) -> Result<PathBuf> {
        self.csv.finish()
    }
}
