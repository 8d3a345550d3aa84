//! Camera frames of a recording: a folder of images whose file names are their timestamps
//! (`<ms>.png`, `<ms>.jpg`), or a `frames.csv` (`path,timestamp_ms`) beside them.
use std::path::{Path, PathBuf};

use curb_data::{Error, Result};
use curb_fs::AtPath;

/// Name of the optional index of an image folder.
pub const FRAMES_CSV: &str = "frames.csv";

/// Where a camera frame's pixels are.
#[derive(Debug, Clone, PartialEq)]
pub enum ImageData {
    /// An image file (PNG or JPEG), copied into the dataset as is.
    File(PathBuf),
    /// An encoded image (PNG or JPEG bytes) with the extension it is written under.
    Encoded {
        /// The encoded bytes.
        bytes: Vec<u8>,
        /// `png` or `jpg`.
        ext: &'static str,
    },
}

/// One camera frame of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Capture time, camera (host) clock, milliseconds.
    pub t_ms: i64,
    /// The image.
    pub image: ImageData,
    /// Where it came from, for messages (`DIR/123.png`, `frames.csv:4`, `/camera #12`).
    pub origin: String,
}

impl CameraFrame {
    /// The extension the frame is written under in the dataset.
    pub fn ext(&self) -> String {
        match &self.image {
            ImageData::File(p) => p
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .map(|e| if e == "jpeg" { "jpg".to_string() } else { e })
                .unwrap_or_else(|| "png".into()),
            ImageData::Encoded { ext, .. } => (*ext).to_string(),
        }
    }
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .is_some_and(|e| e == "png" || e == "jpg" || e == "jpeg")
}

/// Read the camera frames of `dir`, sorted by time: from `dir/frames.csv` when it exists,
/// else from the file names (`<ms>.png`, `<ms>.jpg`, `<ms>.jpeg`; other files are ignored).
/// Two frames of the same time are an error.
pub fn read_image_dir(dir: &Path) -> Result<Vec<CameraFrame>> {
    if !dir.is_dir() {
        return Err(Error::Dataset {
            path: dir.to_path_buf(),
            message: "the camera folder does not exist or is not a directory".into(),
        });
    }
    let index = dir.join(FRAMES_CSV);
    let mut frames = if index.is_file() {
        read_frames_csv(&index, dir)?
    } else {
        let rd = std::fs::read_dir(dir).at(dir)?;
        let mut out = Vec::new();
        for ent in rd {
            let ent = ent.at(dir)?;
            let p = ent.path();
            if !p.is_file() || !is_image(&p) {
                continue;
            }
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let t_ms = stem.parse::<i64>().map_err(|_| {
                Error::invalid(
                    &p,
                    0,
                    "file name",
                    format!(
                        "`{stem}` is not a time: name frames `<milliseconds>.png` (or .jpg), or \
                         list them in {FRAMES_CSV} (path,timestamp_ms)"
                    ),
                )
            })?;
            out.push(CameraFrame {
                t_ms,
                origin: p.display().to_string(),
                image: ImageData::File(p),
            });
        }
        out
    };
    if frames.is_empty() {
        return Err(Error::Dataset {
            path: dir.to_path_buf(),
            message: "no camera frames (<ms>.png / <ms>.jpg files or frames.csv)".into(),
        });
    }
    frames.sort_by(|a, b| a.t_ms.cmp(&b.t_ms).then(a.origin.cmp(&b.origin)));
    for w in frames.windows(2) {
        if w[0].t_ms == w[1].t_ms {
            return Err(Error::invalid(
                dir,
                0,
                "timestamp_ms",
                format!(
                    "two camera frames at {} ms: {} and {}",
                    w[0].t_ms, w[0].origin, w[1].origin
                ),
            ));
        }
    }
    Ok(frames)
}

fn read_frames_csv(index: &Path, dir: &Path) -> Result<Vec<CameraFrame>> {
    let bytes = std::fs::read(index).at(index)?;
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .from_reader(bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes));
    let mut rec = csv::StringRecord::new();
    let bad = |e: csv::Error| {
        let line = e.position().map_or(0, |p| p.line() as usize);
        Error::invalid(index, line, "line", format!("not CSV: {e}"))
    };
    if !rdr.read_record(&mut rec).map_err(bad)? {
        return Err(Error::invalid(
            index,
            1,
            "header",
            "empty file: no header row",
        ));
    }
    let cols: Vec<&str> = rec.iter().collect();
    let (Some(pi), Some(ti)) = (
        cols.iter().position(|c| *c == "path"),
        cols.iter().position(|c| *c == "timestamp_ms"),
    ) else {
        return Err(Error::invalid(
            index,
            1,
            "header",
            "the header must name `path` and `timestamp_ms`",
        ));
    };
    let mut out = Vec::new();
    while rdr.read_record(&mut rec).map_err(bad)? {
        let line = rec.position().map_or(0, |p| p.line() as usize);
        if rec.iter().all(str::is_empty) {
            continue;
        }
        let rel = PathBuf::from(rec.get(pi).unwrap_or(""));
        curb_data::read::check_relative_path(&rel)
            .map_err(|m| Error::invalid(index, line, "path", m))?;
        let p = dir.join(&rel);
        if !p.is_file() {
            return Err(Error::invalid(
                index,
                line,
                "path",
                format!("{} does not exist", p.display()),
            ));
        }
        if !is_image(&p) {
            return Err(Error::invalid(
                index,
                line,
                "path",
                "the image must be a .png, .jpg or .jpeg file",
            ));
        }
        let t = rec.get(ti).unwrap_or("");
        let t_ms = t.parse::<i64>().map_err(|_| {
            Error::invalid(
                index,
                line,
                "timestamp_ms",
                format!("must be an integer number of milliseconds, got `{t}`"),
            )
        })?;
        out.push(CameraFrame {
            t_ms,
            image: ImageData::File(p),
            origin: format!("{}:{line}", index.display()),
        });
    }
    Ok(out)
}
