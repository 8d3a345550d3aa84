//! Reading and validating a walker-dataset v1 directory (`dataset.toml`, `camera.csv`,
//! `leddar.csv`, LJR records). Every rejection names file, line and field.
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Component, Path, PathBuf};

use curb_fs::AtPath;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::preprocess::N_CHANNELS;
use crate::spec::{
    CameraRecord, DatasetToml, Label, LeddarDistances, LeddarGeometry, LeddarRecord, SPEC_VERSION,
    Split, Tags,
};
use crate::write::{amplitude_column, distance_column};

/// File name of the dataset metadata.
pub const DATASET_TOML: &str = "dataset.toml";
/// File name of the camera index.
pub const CAMERA_CSV: &str = "camera.csv";
/// File name of the Leddar table.
pub const LEDDAR_CSV: &str = "leddar.csv";

/// A validated dataset: metadata plus whichever streams are present.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset root directory.
    pub root: PathBuf,
    /// Parsed `dataset.toml`.
    pub meta: DatasetToml,
    /// `camera.csv` rows, if the file exists.
    pub camera: Option<Vec<CameraRecord>>,
    /// `leddar.csv` rows (or LJR frames), if present.
    pub leddar: Option<Vec<LeddarRecord>>,
    /// Non-fatal findings (e.g. a class with no val frames), for the user to see.
    pub warnings: Vec<String>,
}

impl Dataset {
    /// A content fingerprint of the dataset: its name and every camera and Leddar record
    /// (paths, labels, sessions, timestamps, split column, distances), hashed with 64-bit FNV-1a.
    /// Two datasets with the same fingerprint hold the same frames in the same order, wherever
    /// they lie; a run records it to recognize its own dataset later.
    pub fn fingerprint(&self) -> String {
        let mut h = Fnv1a::default();
        h.bytes(self.meta.name.as_bytes());
        let cam = self.camera.as_deref().unwrap_or(&[]);
        let led = self.leddar.as_deref().unwrap_or(&[]);
        for c in cam {
            h.bytes(c.path.to_string_lossy().as_bytes());
            h.common(c.label, c.session.as_deref(), c.timestamp_ms, c.split);
        }
        h.bytes(b"leddar");
        for l in led {
            h.common(l.label, l.session.as_deref(), l.timestamp_ms, l.split);
            for d in &l.distances {
                h.bytes(&d.map_or(u32::MAX, f32::to_bits).to_le_bytes());
            }
        }
        format!("fnv1a64:{:016x}:{}c{}l", h.0, cam.len(), led.len())
    }

    /// Read and validate the dataset at `root` (does not decode images; see
    /// [`Dataset::verify_images`]).
    pub fn open(root: &Path) -> Result<Self> {
        if !root.is_dir() {
            return Err(Error::Dataset {
                path: root.to_path_buf(),
                message: "dataset root is not a directory".into(),
            });
        }
        let meta = read_dataset_toml(&root.join(DATASET_TOML))?;
        let mut warnings = Vec::new();

        let camera_path = root.join(CAMERA_CSV);
        let camera = if camera_path.exists() {
            let f = open_file(&camera_path)?;
            Some(parse_camera_csv(f, &camera_path, Some(root))?)
        } else {
            None
        };

        let leddar_path = root.join(LEDDAR_CSV);
        let toml_path = root.join(DATASET_TOML);
        let has_leddar = leddar_path.exists() || !meta.ljr.is_empty();
        if has_leddar && meta.leddar.is_none() {
            return Err(Error::invalid(
                &toml_path,
                0,
                "leddar",
                "a [leddar] table (mount_height_m, channel_depression_deg) is required when \
                 leddar.csv or an LJR record is present",
            ));
        }
        let max_range = meta
            .leddar
            .as_ref()
            .map(|g| g.max_range_m)
            .unwrap_or(f64::INFINITY);
        if leddar_path.exists() && !meta.ljr.is_empty() {
            return Err(Error::invalid(
                &toml_path,
                0,
                "ljr",
                "both leddar.csv and `ljr` records are given; use one Leddar source",
            ));
        }
        let leddar = if leddar_path.exists() {
            let f = open_file(&leddar_path)?;
            let (recs, beyond) = parse_leddar_csv(f, &leddar_path, max_range)?;
            if beyond > 0 {
                warnings.push(format!(
                    "{}: {beyond} distance(s) beyond max_range_m = {max_range} m read as no echo",
                    leddar_path.display()
                ));
            }
            Some(recs)
        } else if !meta.ljr.is_empty() {
            let mut all = Vec::new();
            for (i, src) in meta.ljr.iter().enumerate() {
                check_relative_path(&src.path)
                    .map_err(|m| Error::invalid(&toml_path, 0, format!("ljr[{i}].path"), m))?;
                let p = root.join(&src.path);
                if !p.is_file() {
                    return Err(Error::invalid(
                        &toml_path,
                        0,
                        format!("ljr[{i}].path"),
                        format!("LJR record {} does not exist", p.display()),
                    ));
                }
                let session = src.session.clone().unwrap_or_else(|| {
                    src.path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default()
                });
                let recs = crate::ljr::read_ljr(&p, src.label, &session, max_range)?;
                all.extend(recs);
            }
            check_duplicate_ts(
                all.iter()
                    .map(|r| (r.line, r.session.as_deref(), r.timestamp_ms)),
                &toml_path,
            )
            .map_err(|(line, msg)| Error::invalid(&toml_path, line, "ljr", msg))?;
            Some(all)
        } else {
            None
        };

        if camera.is_none() && leddar.is_none() {
            return Err(Error::Dataset {
                path: root.to_path_buf(),
                message: "no frames: neither camera.csv nor leddar.csv (nor an LJR record) exists"
                    .into(),
            });
        }
        if let Some(c) = &camera {
            check_classes(c.iter().map(|r| r.label), &camera_path)?;
        }
        if let Some(l) = &leddar {
            let p = if leddar_path.exists() {
                leddar_path.clone()
            } else {
                toml_path.clone()
            };
            check_classes(l.iter().map(|r| r.label), &p)?;
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            meta,
            camera,
            leddar,
            warnings,
        })
    }

    /// Absolute path of a camera record's image.
    pub fn image_path(&self, rec: &CameraRecord) -> PathBuf {
        self.root.join(&rec.path)
    }

    /// The Leddar geometry (from `dataset.toml`, else the reference default).
    pub fn geometry(&self) -> LeddarGeometry {
        self.meta.leddar.clone().unwrap_or_default()
    }

    /// The Leddar geometry of frames of `session`: its `[[leddar_sessions]]` entry in
    /// `dataset.toml`, else [`Dataset::geometry`].
    pub fn geometry_for_session(&self, session: Option<&str>) -> LeddarGeometry {
        self.meta
            .leddar_for_session(session)
            .cloned()
            .unwrap_or_default()
    }

    /// Decode every camera image (in parallel) and reject a corrupt, truncated or 0×0 one with
    /// its path and camera.csv line. The first bad image in file order is reported.
    pub fn verify_images(&self) -> Result<()> {
        let Some(cam) = &self.camera else {
            return Ok(());
        };
        let bad = cam
            .par_iter()
            .filter_map(|r| verify_image(&self.image_path(r)).err().map(|e| (r.line, e)))
            .min_by_key(|(line, _)| *line);
        match bad {
            None => Ok(()),
            Some((line, e)) => Err(match e {
                Error::Image { path, message } => Error::Image {
                    path,
                    message: format!("{message} (camera.csv line {line})"),
                },
                other => other,
            }),
        }
    }

    /// Counts per label, session and tag of each stream.
    pub fn summary(&self) -> DatasetSummary {
        DatasetSummary {
            name: self.meta.name.clone(),
            camera: self.camera.as_ref().map(|c| {
                StreamSummary::of(
                    c.iter()
                        .map(|r| (r.label, r.session.as_deref(), r.split, &r.tags)),
                )
            }),
            leddar: self.leddar.as_ref().map(|l| {
                let mut s = StreamSummary::of(
                    l.iter()
                        .map(|r| (r.label, r.session.as_deref(), r.split, &r.tags)),
                );
                let mut no_echo = [0usize; N_CHANNELS];
                for r in l {
                    for (n, d) in no_echo.iter_mut().zip(&r.distances) {
                        if d.is_none() {
                            *n += 1;
                        }
                    }
                }
                s.no_echo_per_channel = Some(no_echo);
                s
            }),
        }
    }
}

/// Decode one image fully (PNG/JPEG) and check it has no zero dimension.
pub fn verify_image(path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).at(path)?;
    let img = image::load_from_memory(&bytes).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if img.width() == 0 || img.height() == 0 {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: format!("image is {}×{}", img.width(), img.height()),
        });
    }
    Ok(())
}

/// Counts of one stream.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamSummary {
    /// Number of frames.
    pub frames: usize,
    /// Frames per label, index = class index (negative, positive).
    pub per_label: [usize; 2],
    /// Frames per session and label; frames without a session under `""`.
    pub per_session: BTreeMap<String, [usize; 2]>,
    /// Frames per `split` column value (`train`, `val`, `` for none).
    pub per_split: BTreeMap<String, usize>,
    /// Frames per tag column → value → label counts.
    pub per_tag: BTreeMap<String, BTreeMap<String, [usize; 2]>>,
    /// Leddar only: frames with no echo, per channel (channel 1 first).
    pub no_echo_per_channel: Option<[usize; N_CHANNELS]>,
}

impl StreamSummary {
    fn of<'a>(
        rows: impl Iterator<Item = (Label, Option<&'a str>, Option<Split>, &'a Tags)>,
    ) -> Self {
        let mut s = StreamSummary::default();
        for (label, session, split, tags) in rows {
            let li = label.index();
            s.frames += 1;
            s.per_label[li] += 1;
            s.per_session
                .entry(session.unwrap_or("").to_string())
                .or_default()[li] += 1;
            *s.per_split
                .entry(split.map(crate::write::split_str).unwrap_or("").to_string())
                .or_default() += 1;
            for (k, v) in tags {
                s.per_tag
                    .entry(k.clone())
                    .or_default()
                    .entry(v.clone())
                    .or_default()[li] += 1;
            }
        }
        s
    }
}

/// Counts of a whole dataset ([`Dataset::summary`]); `Display` prints them as a table.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// The dataset name from `dataset.toml`.
    pub name: String,
    /// Camera stream counts, if present.
    pub camera: Option<StreamSummary>,
    /// Leddar stream counts, if present.
    pub leddar: Option<StreamSummary>,
}

impl std::fmt::Display for DatasetSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "dataset `{}`", self.name)?;
        for (name, s) in [("camera", &self.camera), ("leddar", &self.leddar)] {
            let Some(s) = s else {
                writeln!(f, "{name}: absent")?;
                continue;
            };
            writeln!(
                f,
                "{name}: {} frames (negative {}, positive {})",
                s.frames, s.per_label[0], s.per_label[1]
            )?;
            writeln!(f, "  sessions: {}", s.per_session.len())?;
            for (sess, c) in &s.per_session {
                let sess = if sess.is_empty() { "(none)" } else { sess };
                writeln!(
                    f,
                    "    {sess:<24} negative {:>7}  positive {:>7}",
                    c[0], c[1]
                )?;
            }
            let splits: Vec<String> = s
                .per_split
                .iter()
                .map(|(k, v)| format!("{}={v}", if k.is_empty() { "(none)" } else { k }))
                .collect();
            writeln!(f, "  split column: {}", splits.join(", "))?;
            for (tag, vals) in &s.per_tag {
                writeln!(f, "  tag {tag}:")?;
                for (v, c) in vals {
                    writeln!(f, "    {v:<24} negative {:>7}  positive {:>7}", c[0], c[1])?;
                }
            }
            if let Some(ne) = &s.no_echo_per_channel {
                let cells: Vec<String> = ne.iter().map(|n| n.to_string()).collect();
                writeln!(f, "  no-echo frames per channel 1..16: {}", cells.join(" "))?;
            }
        }
        Ok(())
    }
}

fn open_file(path: &Path) -> Result<std::fs::File> {
    Ok(std::fs::File::open(path).at(path)?)
}

/// Read and validate `dataset.toml` (unknown keys denied, `spec_version` = 1, Leddar geometry
/// ranges).
pub fn read_dataset_toml(path: &Path) -> Result<DatasetToml> {
    let text = std::fs::read_to_string(path).at(path)?;
    parse_dataset_toml(&text, path)
}

/// A TOML error of `path` as curb-data's error: its line and dotted key, or `whole` when the
/// error is about no key.
fn toml_invalid(path: &Path, e: curb_config::ConfigError, whole: &str) -> Error {
    let field = if e.key().is_empty() { whole } else { e.key() };
    Error::invalid(path, e.line(), field, e.message())
}

/// [`read_dataset_toml`] on text already in memory; `path` names the file in errors.
pub fn parse_dataset_toml(text: &str, path: &Path) -> Result<DatasetToml> {
    let origin = path.display().to_string();
    let src = curb_config::Source::new(&origin, text);
    let toml_err = |e| toml_invalid(path, e, "dataset.toml");
    // Check the version first so a future spec's new keys are reported as a version problem.
    let value: toml::Table = src.parse().map_err(toml_err)?;
    match value.get("spec_version") {
        None => {
            return Err(Error::invalid(
                path,
                0,
                "spec_version",
                format!("missing; this reader needs spec_version = {SPEC_VERSION}"),
            ));
        }
        Some(toml::Value::Integer(v)) if *v == SPEC_VERSION as i64 => {}
        Some(v) => {
            return Err(Error::invalid(
                path,
                src.line_of("spec_version"),
                "spec_version",
                format!("unsupported spec_version {v}; this reader supports {SPEC_VERSION}"),
            ));
        }
    }
    let meta: DatasetToml = src.parse().map_err(toml_err)?;
    if meta.name.trim().is_empty() {
        return Err(Error::invalid(
            path,
            src.line_of("name"),
            "name",
            "dataset name must not be empty",
        ));
    }
    if let Some(g) = &meta.leddar {
        check_geometry(g).map_err(|(field, msg)| {
            let key = format!("leddar.{field}");
            Error::invalid(path, src.line_of(&key), key, msg)
        })?;
    }
    let mut seen = std::collections::HashSet::new();
    for (i, e) in meta.leddar_sessions.iter().enumerate() {
        let line = src.line_of(&format!("leddar_sessions[{i}].session"));
        if e.session.trim().is_empty() {
            return Err(Error::invalid(
                path,
                line,
                format!("leddar_sessions[{i}].session"),
                "session name must not be empty",
            ));
        }
        if !seen.insert(e.session.as_str()) {
            return Err(Error::invalid(
                path,
                line,
                format!("leddar_sessions[{i}].session"),
                format!("session {:?} is listed twice", e.session),
            ));
        }
        check_geometry(&e.leddar).map_err(|(field, msg)| {
            let key = format!("leddar_sessions[{i}].leddar.{field}");
            Error::invalid(path, src.line_of(&key), key, msg)
        })?;
    }
    Ok(meta)
}

/// A Leddar mounting from a TOML file: the `[leddar]` table of a file such as dataset.toml (its
/// other keys ignored), or the mounting's keys at the top level; checked as dataset.toml's is.
/// Errors name the file, the line and the field.
pub fn read_geometry_toml(path: &Path) -> Result<LeddarGeometry> {
    // A dataset.toml's other keys are not the mounting's business.
    #[derive(serde::Deserialize)]
    struct Wrapped {
        leddar: LeddarGeometry,
    }
    let text = std::fs::read_to_string(path).at(path)?;
    let origin = path.display().to_string();
    let src = curb_config::Source::new(&origin, &text);
    let invalid = |e| toml_invalid(path, e, "leddar");
    let table: toml::Table = src.parse().map_err(invalid)?;
    let (g, prefix) = if table.contains_key("leddar") {
        (src.parse::<Wrapped>().map_err(invalid)?.leddar, "leddar.")
    } else {
        (src.parse::<LeddarGeometry>().map_err(invalid)?, "")
    };
    check_geometry(&g).map_err(|(field, msg)| {
        let key = format!("{prefix}{field}");
        Error::invalid(path, src.line_of(&key), key, msg)
    })?;
    Ok(g)
}

/// Validate a Leddar geometry: `(field, message)` on failure.
pub fn check_geometry(g: &LeddarGeometry) -> std::result::Result<(), (&'static str, String)> {
    if !(g.mount_height_m.is_finite() && g.mount_height_m > 0.0) {
        return Err((
            "mount_height_m",
            format!("must be > 0 metres, got {}", g.mount_height_m),
        ));
    }
    if g.channel_depression_deg.len() != N_CHANNELS {
        return Err((
            "channel_depression_deg",
            format!(
                "needs exactly {N_CHANNELS} angles (channel 1..16), got {}",
                g.channel_depression_deg.len()
            ),
        ));
    }
    for (i, a) in g.channel_depression_deg.iter().enumerate() {
        if !(a.is_finite() && *a > 0.0 && *a <= 90.0) {
            return Err((
                "channel_depression_deg",
                format!(
                    "channel {} angle must be in (0, 90] degrees below horizontal, got {a}",
                    i + 1
                ),
            ));
        }
    }
    if !(g.max_range_m.is_finite() && g.max_range_m > 0.0) {
        return Err((
            "max_range_m",
            format!("must be > 0 metres, got {}", g.max_range_m),
        ));
    }
    Ok(())
}

/// Check an image or record path is relative and stays inside the root: `Err(message)` if not.
pub fn check_relative_path(p: &Path) -> std::result::Result<(), String> {
    if p.as_os_str().is_empty() {
        return Err("empty path".into());
    }
    for c in p.components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            Component::ParentDir => {
                return Err(format!(
                    "path `{}` escapes the dataset root (`..`)",
                    p.display()
                ));
            }
            Component::RootDir | Component::Prefix(_) => {
                return Err(format!(
                    "path `{}` is absolute; paths are relative to the dataset root",
                    p.display()
                ));
            }
        }
    }
    Ok(())
}

/// Column names the spec gives a meaning to (never tags): `path`, `label`, `session`,
/// `timestamp_ms`, `split`, and anything shaped like `dNN` / `aNN`.
pub fn is_reserved_column(name: &str) -> bool {
    matches!(
        name,
        "path" | "label" | "session" | "timestamp_ms" | "split"
    ) || channel_like(name)
}

fn channel_like(name: &str) -> bool {
    let b = name.as_bytes();
    b.len() >= 2 && (b[0] == b'd' || b[0] == b'a') && b[1..].iter().all(u8::is_ascii_digit)
}

/// A parsed CSV header: column name → index.
struct Header {
    cols: HashMap<String, usize>,
    names: Vec<String>,
}

impl Header {
    fn parse(rec: &csv::StringRecord, path: &Path) -> Result<Self> {
        let mut cols = HashMap::new();
        let mut names = Vec::new();
        for (i, raw) in rec.iter().enumerate() {
            let name = raw.trim().to_string();
            if name.is_empty() {
                return Err(Error::invalid(
                    path,
                    1,
                    format!("column {}", i + 1),
                    "empty column name in the header",
                ));
            }
            if cols.insert(name.clone(), i).is_some() {
                return Err(Error::invalid(
                    path,
                    1,
                    name,
                    "column appears more than once in the header (extra column)",
                ));
            }
            names.push(name);
        }
        Ok(Header { cols, names })
    }

    fn get(&self, name: &str) -> Option<usize> {
        self.cols.get(name).copied()
    }

    fn require(&self, name: &str, path: &Path) -> Result<usize> {
        self.get(name)
            .ok_or_else(|| Error::invalid(path, 1, name, "required column is missing"))
    }
}

fn csv_reader<R: Read>(r: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(r)
}

fn csv_error(path: &Path, e: &csv::Error) -> Error {
    let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
    Error::invalid(path, line, "row", format!("cannot read CSV: {e}"))
}

/// Reads records one by one with their 1-based line; checks the field count.
fn rows<R: Read>(
    rdr: &mut csv::Reader<R>,
    path: &Path,
    ncols: usize,
    header: &Header,
    mut f: impl FnMut(usize, &csv::StringRecord) -> Result<()>,
) -> Result<()> {
    let mut rec = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut rec) {
            Ok(false) => return Ok(()),
            Ok(true) => {}
            Err(e) => return Err(csv_error(path, &e)),
        }
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
        // A blank line (one empty field) is skipped, as most CSV tools do.
        if rec.len() == 1 && rec.get(0).is_some_and(str::is_empty) && ncols > 1 {
            continue;
        }
        if rec.len() != ncols {
            let field = if rec.len() > ncols {
                format!("column {}", ncols + 1)
            } else {
                header
                    .names
                    .get(rec.len())
                    .cloned()
                    .unwrap_or_else(|| "row".into())
            };
            let what = if rec.len() > ncols {
                "extra"
            } else {
                "missing"
            };
            return Err(Error::invalid(
                path,
                line,
                field,
                format!(
                    "{what} column: the header has {ncols} columns, this row {}",
                    rec.len()
                ),
            ));
        }
        f(line, &rec)?;
    }
}

/// The optional common columns of both CSVs.
struct Common {
    label: usize,
    session: Option<usize>,
    ts: Option<usize>,
    split: Option<usize>,
}

impl Common {
    fn of(h: &Header, path: &Path) -> Result<Self> {
        Ok(Common {
            label: h.require("label", path)?,
            session: h.get("session"),
            ts: h.get("timestamp_ms"),
            split: h.get("split"),
        })
    }

    #[allow(clippy::type_complexity)]
    fn parse(
        &self,
        rec: &csv::StringRecord,
        path: &Path,
        line: usize,
    ) -> Result<(Label, Option<String>, Option<i64>, Option<Split>)> {
        let cell = |i: usize| rec.get(i).unwrap_or("");
        let l = cell(self.label);
        let label = Label::parse(l).ok_or_else(|| {
            Error::invalid(
                path,
                line,
                "label",
                format!("unknown label `{l}` (expected `positive` or `negative`)"),
            )
        })?;
        let session = self
            .session
            .map(cell)
            .filter(|s| !s.is_empty())
            .map(str::to_string);
        let ts = match self.ts.map(cell).filter(|s| !s.is_empty()) {
            None => None,
            Some(t) => Some(t.parse::<i64>().map_err(|_| {
                Error::invalid(
                    path,
                    line,
                    "timestamp_ms",
                    format!("`{t}` is not an integer number of milliseconds"),
                )
            })?),
        };
        let split = match self.split.map(cell).filter(|s| !s.is_empty()) {
            None => None,
            Some(s) => Some(Split::parse(s).ok_or_else(|| {
                Error::invalid(
                    path,
                    line,
                    "split",
                    format!("unknown split `{s}` (expected `train`, `val` or empty)"),
                )
            })?),
        };
        Ok((label, session, ts, split))
    }
}

fn tags_of(rec: &csv::StringRecord, tag_cols: &[(usize, String)]) -> Tags {
    tag_cols
        .iter()
        .filter_map(|(i, name)| {
            rec.get(*i)
                .filter(|v| !v.is_empty())
                .map(|v| (name.clone(), v.to_string()))
        })
        .collect()
}

/// Check (session, timestamp) pairs are unique; `Err((line, message))` at the second one.
fn check_duplicate_ts<'a>(
    items: impl Iterator<Item = (usize, Option<&'a str>, Option<i64>)>,
    _path: &Path,
) -> std::result::Result<(), (usize, String)> {
    let mut seen: HashMap<(&str, i64), usize> = HashMap::new();
    for (line, s, t) in items {
        if let Some(t) = t {
            let s = s.unwrap_or("");
            if let Some(first) = seen.insert((s, t), line) {
                return Err((
                    line,
                    format!(
                        "duplicate (session, timestamp_ms) = (`{s}`, {t}); first at line {first}"
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn check_classes(labels: impl Iterator<Item = Label>, path: &Path) -> Result<()> {
    let mut n = [0usize; 2];
    for l in labels {
        n[l.index()] += 1;
    }
    if n[0] + n[1] == 0 {
        return Err(Error::Dataset {
            path: path.to_path_buf(),
            message: "no frames (header only)".into(),
        });
    }
    if n[0] == 0 || n[1] == 0 {
        let only = if n[0] == 0 { "positive" } else { "negative" };
        return Err(Error::Dataset {
            path: path.to_path_buf(),
            message: format!(
                "one class only: all {} frames are {only}; both classes are needed",
                n[0] + n[1]
            ),
        });
    }
    Ok(())
}

/// Parse `camera.csv` content. `root` given: image paths must exist under it. Never panics on
/// arbitrary input.
pub fn parse_camera_csv<R: Read>(
    r: R,
    path: &Path,
    root: Option<&Path>,
) -> Result<Vec<CameraRecord>> {
    let mut rdr = csv_reader(r);
    let mut hrec = csv::StringRecord::new();
    match rdr.read_record(&mut hrec) {
        Ok(true) => {}
        Ok(false) => {
            return Err(Error::invalid(
                path,
                1,
                "header",
                "empty file: no header row",
            ));
        }
        Err(e) => return Err(csv_error(path, &e)),
    }
    let h = Header::parse(&hrec, path)?;
    let pcol = h.require("path", path)?;
    let common = Common::of(&h, path)?;
    let mut tag_cols = Vec::new();
    for (i, name) in h.names.iter().enumerate() {
        if channel_like(name) {
            return Err(Error::invalid(
                path,
                1,
                name.as_str(),
                "Leddar channel columns belong in leddar.csv, not camera.csv",
            ));
        }
        if !is_reserved_column(name) {
            tag_cols.push((i, name.clone()));
        }
    }
    let mut out = Vec::new();
    rows(&mut rdr, path, h.names.len(), &h, |line, rec| {
        let p = rec.get(pcol).unwrap_or("");
        let rel = PathBuf::from(p);
        check_relative_path(&rel).map_err(|m| Error::invalid(path, line, "path", m))?;
        if let Some(root) = root {
            let abs = root.join(&rel);
            if !abs.is_file() {
                return Err(Error::invalid(
                    path,
                    line,
                    "path",
                    format!("image `{p}` does not exist under {}", root.display()),
                ));
            }
        }
        let (label, session, timestamp_ms, split) = common.parse(rec, path, line)?;
        out.push(CameraRecord {
            line,
            path: rel,
            label,
            session,
            timestamp_ms,
            split,
            tags: tags_of(rec, &tag_cols),
        });
        Ok(())
    })?;
    check_duplicate_ts(
        out.iter()
            .map(|r| (r.line, r.session.as_deref(), r.timestamp_ms)),
        path,
    )
    .map_err(|(line, msg)| Error::invalid(path, line, "timestamp_ms", msg))?;
    Ok(out)
}

/// Parse one distance cell (metres): empty = no echo; beyond `max_range_m` = no echo (counted
/// in the returned flag). Negative, non-finite or non-numeric text is an error message.
pub fn parse_distance(
    s: &str,
    max_range_m: f64,
) -> std::result::Result<(Option<f32>, bool), String> {
    if s.is_empty() {
        return Ok((None, false));
    }
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of metres (empty cell = no echo)"))?;
    if !v.is_finite() {
        return Err(format!(
            "`{s}` is not a finite distance (leave the cell empty for no echo)"
        ));
    }
    if v < 0.0 {
        return Err(format!("negative distance `{s}` metres"));
    }
    if v > max_range_m {
        return Ok((None, true));
    }
    Ok((Some(v as f32), false))
}

/// Parse `leddar.csv` content; returns the rows and how many distances beyond `max_range_m`
/// were read as no echo. Never panics on arbitrary input.
pub fn parse_leddar_csv<R: Read>(
    r: R,
    path: &Path,
    max_range_m: f64,
) -> Result<(Vec<LeddarRecord>, usize)> {
    let mut rdr = csv_reader(r);
    let mut hrec = csv::StringRecord::new();
    match rdr.read_record(&mut hrec) {
        Ok(true) => {}
        Ok(false) => {
            return Err(Error::invalid(
                path,
                1,
                "header",
                "empty file: no header row",
            ));
        }
        Err(e) => return Err(csv_error(path, &e)),
    }
    let h = Header::parse(&hrec, path)?;
    let common = Common::of(&h, path)?;
    if let Some(p) = h.get("path") {
        return Err(Error::invalid(
            path,
            1,
            h.names[p].as_str(),
            "`path` belongs in camera.csv, not leddar.csv",
        ));
    }
    let mut dcols = [0usize; N_CHANNELS];
    for (i, c) in dcols.iter_mut().enumerate() {
        *c = h.require(&distance_column(i), path)?;
    }
    let acols: Vec<Option<usize>> = (0..N_CHANNELS)
        .map(|i| h.get(&amplitude_column(i)))
        .collect();
    let n_amp = acols.iter().flatten().count();
    if n_amp != 0 && n_amp != N_CHANNELS {
        let missing = acols
            .iter()
            .position(Option::is_none)
            .map(amplitude_column)
            .unwrap_or_default();
        return Err(Error::invalid(
            path,
            1,
            missing,
            "amplitude columns are all (a01..a16) or none; this one is missing",
        ));
    }
    let expected: Vec<String> = (0..N_CHANNELS)
        .flat_map(|i| [distance_column(i), amplitude_column(i)])
        .collect();
    let mut tag_cols = Vec::new();
    for (i, name) in h.names.iter().enumerate() {
        if channel_like(name) && !expected.contains(name) {
            return Err(Error::invalid(
                path,
                1,
                name.as_str(),
                "unexpected channel column: the Leddar M16 has channels 01..16",
            ));
        }
        if !is_reserved_column(name) {
            tag_cols.push((i, name.clone()));
        }
    }
    let mut beyond = 0usize;
    let mut out = Vec::new();
    rows(&mut rdr, path, h.names.len(), &h, |line, rec| {
        let (label, session, timestamp_ms, split) = common.parse(rec, path, line)?;
        let mut distances: LeddarDistances = [None; N_CHANNELS];
        for (ch, (d, &col)) in distances.iter_mut().zip(&dcols).enumerate() {
            let (v, far) = parse_distance(rec.get(col).unwrap_or(""), max_range_m)
                .map_err(|m| Error::invalid(path, line, distance_column(ch), m))?;
            *d = v;
            beyond += far as usize;
        }
        let amplitudes = if n_amp == N_CHANNELS {
            let mut a = [0.0f32; N_CHANNELS];
            for (ch, (v, col)) in a.iter_mut().zip(&acols).enumerate() {
                let s = col.and_then(|c| rec.get(c)).unwrap_or("");
                if s.is_empty() {
                    continue;
                }
                let x: f32 = s
                    .parse()
                    .ok()
                    .filter(|x: &f32| x.is_finite())
                    .ok_or_else(|| {
                        Error::invalid(
                            path,
                            line,
                            amplitude_column(ch),
                            format!("`{s}` is not a finite amplitude"),
                        )
                    })?;
                *v = x;
            }
            Some(a)
        } else {
            None
        };
        out.push(LeddarRecord {
            line,
            label,
            session,
            timestamp_ms,
            split,
            distances,
            amplitudes,
            tags: tags_of(rec, &tag_cols),
        });
        Ok(())
    })?;
    check_duplicate_ts(
        out.iter()
            .map(|r| (r.line, r.session.as_deref(), r.timestamp_ms)),
        path,
    )
    .map_err(|(line, msg)| Error::invalid(path, line, "timestamp_ms", msg))?;
    Ok((out, beyond))
}

/// 64-bit FNV-1a over a canonical byte stream (stable across platforms and Rust versions).
struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b.iter().chain(&[0xff]) {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn common(
        &mut self,
        label: Label,
        session: Option<&str>,
        ts: Option<i64>,
        split: Option<Split>,
    ) {
        self.bytes(label.as_str().as_bytes());
        self.bytes(session.unwrap_or("\u{0}").as_bytes());
        self.bytes(&ts.map_or([0xfe; 8], i64::to_le_bytes));
        self.bytes(match split {
            Some(Split::Train) => b"train",
            Some(Split::Val) => b"val",
            None => b"-",
        });
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
pub(crate) mod tests {
    use super::*;
    use crate::write::{CameraCsvWriter, LeddarCsvWriter, write_dataset_toml};
    use proptest::prelude::*;

    fn examples() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data_specs/examples")
    }

    #[test]
    fn per_session_leddar_geometry_is_read_and_checked() -> Result<()> {
        let fan: Vec<String> = (0..N_CHANNELS).map(|i| format!("{}", 10 + 2 * i)).collect();
        let head = format!(
            "spec_version = 1\nname = \"w\"\n[leddar]\nmount_height_m = 0.9\n\
             channel_depression_deg = [{}]\n",
            fan.join(", ")
        );
        let entry = |s: &str, h: f64| {
            format!(
                "[[leddar_sessions]]\nsession = \"{s}\"\n[leddar_sessions.leddar]\n\
                 mount_height_m = {h}\nchannel_depression_deg = [{}]\n",
                fan.join(", ")
            )
        };
        let path = Path::new("dataset.toml");
        let meta = parse_dataset_toml(
            &format!("{head}{}{}", entry("a", 0.7), entry("b", 1.1)),
            path,
        )?;
        assert_eq!(
            meta.leddar_for_session(Some("b")).map(|g| g.mount_height_m),
            Some(1.1)
        );
        assert_eq!(
            meta.leddar_for_session(Some("z")).map(|g| g.mount_height_m),
            Some(0.9)
        );
        assert_eq!(
            meta.leddar_for_session(None).map(|g| g.mount_height_m),
            Some(0.9)
        );
        let text = format!("{head}{}{}", entry("a", 0.7), entry("a", 1.1));
        let e = parse_dataset_toml(&text, path).unwrap_err().to_string();
        assert!(
            e.contains("leddar_sessions[1].session") && e.contains("twice"),
            "{e}"
        );
        // The second listing's line, not the first's.
        let line = text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.contains("\"a\""))
            .last()
            .unwrap()
            .0
            + 1;
        assert!(
            e.starts_with(&format!("dataset.toml:{line}:")),
            "line {line} named: {e}"
        );
        let text = format!("{head}{}{}", entry("a", 0.7), entry("b", -1.0));
        let e = parse_dataset_toml(&text, path).unwrap_err().to_string();
        assert!(
            e.contains("leddar_sessions[1].leddar.mount_height_m"),
            "{e}"
        );
        // The line of the value itself, in the second session's table.
        let line = text.lines().position(|l| l.contains("= -1")).unwrap() + 1;
        assert!(
            e.starts_with(&format!("dataset.toml:{line}:")),
            "line {line} named: {e}"
        );
        Ok(())
    }

    #[test]
    fn a_mounting_file_is_a_leddar_table_or_its_keys() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let fan: Vec<String> = (0..16).map(|i| format!("{}.0", 14 + 2 * i)).collect();
        let keys = format!(
            "mount_height_m = 0.8\nchannel_depression_deg = [{}]\n",
            fan.join(", ")
        );
        // A whole dataset.toml: the [leddar] table is read, the rest ignored.
        let ds = dir.path().join("dataset.toml");
        std::fs::write(
            &ds,
            format!("spec_version = 1\nname = \"w\"\n[leddar]\n{keys}"),
        )
        .unwrap();
        assert_eq!(read_geometry_toml(&ds)?.mount_height_m, 0.8);
        let top = dir.path().join("m.toml");
        std::fs::write(&top, format!("# unit 2\n{keys}")).unwrap();
        assert_eq!(read_geometry_toml(&top)?.channel_depression_deg[1], 16.0);
        // A bad value or a typo: the file, its line and the field.
        std::fs::write(&top, format!("# unit 2\n{}", keys.replace("0.8", "-0.8"))).unwrap();
        let e = read_geometry_toml(&top).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:2: field `mount_height_m`", top.display())),
            "{e}"
        );
        std::fs::write(&top, keys.replace("mount_height_m", "mount_hieght_m")).unwrap();
        let e = read_geometry_toml(&top).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:1: field `mount_hieght_m`", top.display())),
            "{e}"
        );
        Ok(())
    }

    #[test]
    fn spec_examples_open_and_verify() -> Result<()> {
        let ds = Dataset::open(&examples().join("walker-small"))?;
        ds.verify_images()?;
        let cam = ds.camera.as_ref().unwrap();
        let led = ds.leddar.as_ref().unwrap();
        assert_eq!((cam.len(), led.len()), (8, 8));
        assert_eq!(cam[0].tags.get("weather").map(String::as_str), Some("dry"));
        assert!(
            !cam[7].tags.contains_key("light"),
            "empty tag cell = not set"
        );
        assert_eq!(led[1].distances[4], None, "empty cell = no echo");
        assert_eq!(led[5].distances[..2], [None, None]);
        assert_eq!(led[0].distances[0], Some(1.80));
        let s = ds.summary();
        assert_eq!(s.camera.as_ref().unwrap().per_label, [4, 4]);
        assert_eq!(
            s.leddar.as_ref().unwrap().no_echo_per_channel.unwrap()[..5],
            [1, 1, 0, 0, 1]
        );
        assert!(s.to_string().contains("walk2"));

        let ds = Dataset::open(&examples().join("walker-ljr"))?;
        let led = ds.leddar.as_ref().unwrap();
        assert_eq!(led.len(), 5);
        assert_eq!(
            led[1].distances[0],
            Some(1.79),
            "nearest of two valid echoes"
        );
        assert_eq!(led[1].distances[4], None, "channel without echo");
        assert_eq!(led[2].distances[0], Some(1.81), "invalid-flag echo skipped");
        assert_eq!(
            led[3].session.as_deref(),
            Some("curb"),
            "session = file stem"
        );
        assert_eq!(led[4].line, 5, "blank line counted");
        Ok(())
    }

    #[test]
    fn schemas_are_json() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data_specs");
        for f in [
            "dataset.schema.json",
            "camera.csv.schema.json",
            "leddar.csv.schema.json",
        ] {
            let t = std::fs::read_to_string(dir.join(f)).unwrap();
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            assert!(v.get("properties").is_some(), "{f}");
        }
    }

    #[test]
    fn columns_in_any_order_and_bom() -> Result<()> {
        let text = "\u{feff}weather,label,path\nrain,positive,a.png\n";
        let r = parse_camera_csv(text.as_bytes(), Path::new("camera.csv"), None)?;
        assert_eq!(r[0].label, Label::Positive);
        assert_eq!(r[0].path, PathBuf::from("a.png"));
        assert_eq!(r[0].tags.get("weather").map(String::as_str), Some("rain"));
        assert_eq!(r[0].line, 2);
        Ok(())
    }

    #[test]
    fn toml_errors_name_lines() {
        let p = Path::new("dataset.toml");
        let e = parse_dataset_toml("spec_version = 1\nname = \"x\"\nfoo = 2\n", p).unwrap_err();
        assert!(
            matches!(&e, Error::Invalid { line: 3, field, .. } if field == "foo"),
            "{e}"
        );
        let e = parse_dataset_toml("name = \"x\"\nspec_version = 7\n", p).unwrap_err();
        assert!(matches!(e, Error::Invalid { line: 2, .. }), "{e}");
    }

    fn arb_tag() -> impl Strategy<Value = String> {
        "[a-z ,\"]{0,6}".prop_map(|s| s.trim().to_string())
    }

    fn arb_leddar() -> impl Strategy<Value = LeddarRecord> {
        (
            any::<bool>(),
            proptest::option::of("[a-z0-9_]{1,5}"),
            proptest::option::of(any::<i64>()),
            proptest::option::of(any::<bool>()),
            proptest::collection::vec(proptest::option::of(0.0f32..60.0), N_CHANNELS),
            proptest::option::of(proptest::collection::vec(-1e6f32..1e6, N_CHANNELS)),
            arb_tag(),
        )
            .prop_map(|(pos, session, ts, split, d, a, tag)| LeddarRecord {
                line: 0,
                label: if pos {
                    Label::Positive
                } else {
                    Label::Negative
                },
                session,
                timestamp_ms: ts,
                split: split.map(|v| if v { Split::Val } else { Split::Train }),
                distances: d.try_into().unwrap(),
                amplitudes: a.map(|a| a.try_into().unwrap()),
                tags: if tag.is_empty() {
                    Tags::new()
                } else {
                    [("weather".to_string(), tag)].into()
                },
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn leddar_csv_round_trips(recs in proptest::collection::vec(arb_leddar(), 1..8), amps in any::<bool>()) {
            let dir = tempfile::tempdir().unwrap();
            let mut w = LeddarCsvWriter::create(dir.path(), amps, &["weather".to_string()]).unwrap();
            let mut want = Vec::new();
            let mut seen = std::collections::HashSet::new();
            for r in &recs {
                if r.timestamp_ms.is_some() && !seen.insert((r.session.clone(), r.timestamp_ms)) {
                    continue;
                }
                w.write(r).unwrap();
                let mut r = r.clone();
                r.line = want.len() + 2;
                r.amplitudes = if amps { Some(r.amplitudes.unwrap_or([0.0; N_CHANNELS])) } else { None };
                want.push(r);
            }
            let path = w.finish().unwrap();
            let (got, beyond) = parse_leddar_csv(std::fs::File::open(&path).unwrap(), &path, 100.0).unwrap();
            prop_assert_eq!(beyond, 0);
            prop_assert_eq!(got, want);
        }

        #[test]
        fn camera_csv_round_trips(labels in proptest::collection::vec((any::<bool>(), proptest::option::of(0i64..5), arb_tag()), 1..8)) {
            let dir = tempfile::tempdir().unwrap();
            let mut w = CameraCsvWriter::create(dir.path(), &["light".to_string()]).unwrap();
            let mut want = Vec::new();
            for (i, (pos, ts, tag)) in labels.iter().enumerate() {
                let r = CameraRecord {
                    line: i + 2,
                    path: PathBuf::from(format!("img/{i}.png")),
                    label: if *pos { Label::Positive } else { Label::Negative },
                    session: Some(format!("s{i}")),
                    timestamp_ms: *ts,
                    split: None,
                    tags: if tag.is_empty() { Tags::new() } else { [("light".to_string(), tag.clone())].into() },
                };
                w.write(&r).unwrap();
                want.push(r);
            }
            let path = w.finish().unwrap();
            let got = parse_camera_csv(std::fs::File::open(&path).unwrap(), &path, None).unwrap();
            prop_assert_eq!(got, want);
        }

        #[test]
        fn readers_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400), text in "[a-z0-9_,.\\-\n\" ]{0,300}") {
            let p = Path::new("x");
            let _ = parse_camera_csv(&bytes[..], p, None);
            let _ = parse_leddar_csv(&bytes[..], p, 50.0);
            let _ = crate::ljr::parse_ljr(&bytes, p, 50.0);
            let _ = parse_dataset_toml(&String::from_utf8_lossy(&bytes), p);
            let hdr = format!("label,session,timestamp_ms,{}\n", (0..16).map(distance_column).collect::<Vec<_>>().join(","));
            let _ = parse_leddar_csv(format!("{hdr}{text}").as_bytes(), p, 50.0);
            let _ = parse_camera_csv(format!("path,label\n{text}").as_bytes(), p, None);
            let ljr = format!("{{\"header\":{{\"prot_version\":1,\"devicetype\":9}}}}\n{{\"prop\":[]}}\n{text}");
            let _ = crate::ljr::parse_ljr(ljr.as_bytes(), p, 50.0);
        }
    }

    /// A Leddar-only dataset at `root` (the default mounting) holding `records`, opened.
    pub(crate) fn leddar_only_dataset(
        root: &Path,
        records: impl IntoIterator<Item = LeddarRecord>,
    ) -> Result<Dataset> {
        write_dataset_toml(
            root,
            &DatasetToml {
                spec_version: 1,
                name: "w".into(),
                description: None,
                leddar: Some(LeddarGeometry::default()),
                ljr: vec![],
                leddar_sessions: vec![],
            },
        )?;
        let mut w = LeddarCsvWriter::create(root, false, &[])?;
        for r in records {
            w.write(&r)?;
        }
        w.finish()?;
        Dataset::open(root)
    }

    #[test]
    fn written_dataset_opens() -> Result<()> {
        let dir = tempfile::tempdir().unwrap();
        let records = [Label::Negative, Label::Positive]
            .into_iter()
            .enumerate()
            .map(|(i, l)| LeddarRecord {
                line: 0,
                label: l,
                session: None,
                timestamp_ms: Some(i as i64),
                split: None,
                distances: [Some(1.25); N_CHANNELS],
                amplitudes: None,
                tags: Tags::new(),
            });
        let ds = leddar_only_dataset(dir.path(), records)?;
        assert_eq!(ds.leddar.map(|l| l.len()), Some(2));
        assert!(ds.camera.is_none());
        Ok(())
    }
}
