//! Turning the streams of a recording into a walker-dataset v1 directory: clocks aligned,
//! frames labelled by time, images written beside `camera.csv`, Leddar frames in `leddar.csv`,
//! the pairing the dataset spec defines reported. Nothing is written before the whole input
//! has been read and checked; a new dataset is built in a temporary folder and renamed into
//! place, and an import into an existing dataset adds its files and rewrites the CSVs
//! atomically.
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use curb_data::read::{CAMERA_CSV, DATASET_TOML, LEDDAR_CSV};
use curb_data::write::write_atomic;
use curb_data::{
    CameraCsvWriter, CameraRecord, Dataset, DatasetToml, Error, Label, LeddarCsvWriter,
    LeddarDistances, LeddarGeometry, LeddarRecord, PairOptions, PairingMode, PairingStats, Result,
    SPEC_VERSION, Tags, pair_with,
};
use curb_fs::AtPath;

use crate::camera::{CameraFrame, ImageData};
use crate::labels::Labelling;

/// One Leddar frame of a recording, on its own clock.
#[derive(Debug, Clone, PartialEq)]
pub struct LeddarFrame {
    /// Time on the Leddar's clock, milliseconds.
    pub t_ms: i64,
    /// The 16 channel distances, metres; `None` = no echo.
    pub distances: LeddarDistances,
    /// The 16 amplitudes (sensor units), when the source has them.
    pub amplitudes: Option<[f32; 16]>,
}

/// How the Leddar clock is put on the camera clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockAlign {
    /// Add this many milliseconds to every Leddar time.
    Offset(i64),
    /// Align the first frames of both streams (the Leddar clock is sensor uptime).
    FirstFrames,
}

/// The streams of one recording.
#[derive(Debug, Clone, Default)]
pub struct Streams {
    /// Camera frames, in time order.
    pub camera: Vec<CameraFrame>,
    /// Leddar frames, in time order.
    pub leddar: Vec<LeddarFrame>,
    /// The recording's name, default session (its file stem).
    pub stem: String,
}

/// Options of [`import`].
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// How frames get labels (and, with a labels file and no `session`, sessions).
    pub labelling: Labelling,
    /// Session of every frame; `None`: the labels file's session covering the frame, or the
    /// recording's stem with a whole-input label.
    pub session: Option<String>,
    /// Leddar clock → camera clock.
    pub align: ClockAlign,
    /// Synchronized-pairing tolerance reported on, milliseconds.
    pub tolerance_ms: i64,
    /// Leddar geometry written to a new dataset's `dataset.toml`.
    pub geometry: LeddarGeometry,
    /// Name of a new dataset (default: the output folder's name).
    pub name: Option<String>,
    /// Import into an existing dataset (new sessions only) instead of refusing it.
    pub exist_ok: bool,
}

/// What an import did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The dataset directory written.
    pub out: PathBuf,
    /// Milliseconds added to the Leddar clock, and whether it came from aligning first frames.
    pub offset_ms: i64,
    /// True when the offset was derived by aligning the first frames.
    pub offset_derived: bool,
    /// Camera frames written / left out (outside every label range).
    pub camera_written: usize,
    /// Camera frames outside every label range.
    pub camera_unlabelled: usize,
    /// Leddar frames written.
    pub leddar_written: usize,
    /// Leddar frames outside every label range.
    pub leddar_unlabelled: usize,
    /// Frames written per label (negative, positive), camera and Leddar added.
    pub per_label: [usize; 2],
    /// Sessions this import wrote.
    pub sessions: Vec<String>,
    /// Synchronized pairing of the frames this import wrote, as `check` and `train` see it.
    pub pairing: Option<PairingStats>,
    /// True when an existing dataset was extended.
    pub merged: bool,
    /// Whether the dataset now holds both classes in every stream (what `check` requires).
    pub both_classes: bool,
}

impl std::fmt::Display for ImportReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "clock: Leddar time + {} ms = camera time{}",
            self.offset_ms,
            if self.offset_derived {
                " (aligned the first frames of both streams; pass --leddar-offset-ms to set it)"
            } else {
                ""
            }
        )?;
        writeln!(
            f,
            "camera: {} frames written, {} left out (outside every label range)",
            self.camera_written, self.camera_unlabelled
        )?;
        writeln!(
            f,
            "leddar: {} frames written, {} left out (outside every label range)",
            self.leddar_written, self.leddar_unlabelled
        )?;
        writeln!(
            f,
            "labels: {} negative, {} positive; sessions: {}",
            self.per_label[0],
            self.per_label[1],
            self.sessions.join(", ")
        )?;
        if let Some(p) = &self.pairing {
            writeln!(
                f,
                "pairing (synchronized, as check/train pair them): {} camera frames paired; \
                 dropped: {} without a Leddar frame within the tolerance, {} whose nearest \
                 Leddar frame has the other label; {} Leddar frames paired with no camera frame",
                p.samples, p.camera_unmatched, p.label_mismatch, p.leddar_unused
            )?;
        }
        if !self.both_classes {
            writeln!(
                f,
                "note: the dataset does not yet hold both classes in every stream, which \
                 `check` and `train` need: import a walk of the other class into the same \
                 folder with --exist-ok"
            )?;
        }
        Ok(())
    }
}

/// Check a session name: it becomes a folder name under `images/`.
pub fn check_session(s: &str) -> std::result::Result<(), String> {
    let ok = !s.is_empty()
        && !s.starts_with('.')
        && s.len() <= 100
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "session `{s}` must be 1-100 characters of A-Z a-z 0-9 . _ - (not starting with .)"
        ))
    }
}

/// The session and label of a frame at camera time `t`; `Ok(None)` = left out.
fn label_frame(opts: &ImportOptions, stem: &str, t: i64) -> Result<Option<(String, Label, Tags)>> {
    match (&opts.labelling, &opts.session) {
        (Labelling::Whole(l), s) => Ok(Some((
            s.clone().unwrap_or_else(|| stem.to_string()),
            *l,
            Tags::new(),
        ))),
        (Labelling::Ranges(r), Some(s)) => {
            Ok(r.at(s, t).map(|x| (s.clone(), x.label, x.tags.clone())))
        }
        (Labelling::Ranges(r), None) => {
            let mut hit: Option<(&String, &crate::labels::LabelRange)> = None;
            for s in r.sessions.keys() {
                if let Some(x) = r.at(s, t) {
                    if let Some((s0, x0)) = hit {
                        return Err(Error::invalid(
                            &r.path,
                            x.line,
                            "session",
                            format!(
                                "time {t} ms lies in ranges of two sessions (`{s0}`, line {}; \
                                 `{s}`, line {}): pass --session to choose one",
                                x0.line, x.line
                            ),
                        ));
                    }
                    hit = Some((s, x));
                }
            }
            Ok(hit.map(|(s, x)| (s.clone(), x.label, x.tags.clone())))
        }
    }
}

/// Import `streams` into the walker dataset `out`. `progress(done, total)` is called as
/// images are written.
pub fn import(
    streams: &Streams,
    out: &Path,
    opts: &ImportOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<ImportReport> {
    if let Some(s) = &opts.session {
        check_session(s).map_err(|m| Error::invalid(out, 0, "session", m))?;
    }
    // Refuse or open the output before any work.
    let existing = existing_dataset(out, opts.exist_ok)?;

    let (offset_ms, offset_derived) =
        match (opts.align, streams.camera.first(), streams.leddar.first()) {
            (ClockAlign::Offset(o), _, _) => (o, false),
            (ClockAlign::FirstFrames, Some(c), Some(l)) => (c.t_ms - l.t_ms, true),
            (ClockAlign::FirstFrames, _, _) => (0, true),
        };

    // Label every frame (camera clock).
    let mut cam: Vec<(usize, CameraRecord)> = Vec::new();
    let mut camera_unlabelled = 0;
    for (i, f) in streams.camera.iter().enumerate() {
        match label_frame(opts, &streams.stem, f.t_ms)? {
            None => camera_unlabelled += 1,
            Some((session, label, tags)) => {
                check_session(&session).map_err(|m| Error::invalid(out, 0, "session", m))?;
                let path = PathBuf::from(format!("images/{session}/{}.{}", f.t_ms, f.ext()));
                cam.push((
                    i,
                    CameraRecord {
                        line: 0,
                        path,
                        label,
                        session: Some(session),
                        timestamp_ms: Some(f.t_ms),
                        split: None,
                        tags,
                    },
                ));
            }
        }
    }
    let mut led: Vec<LeddarRecord> = Vec::new();
    let mut leddar_unlabelled = 0;
    for f in &streams.leddar {
        let t = f.t_ms.checked_add(offset_ms).ok_or_else(|| {
            Error::invalid(
                out,
                0,
                "leddar-offset-ms",
                "the offset overflows the Leddar times",
            )
        })?;
        match label_frame(opts, &streams.stem, t)? {
            None => leddar_unlabelled += 1,
            Some((session, label, tags)) => led.push(LeddarRecord {
                line: 0,
                label,
                session: Some(session),
                timestamp_ms: Some(t),
                split: None,
                distances: f.distances,
                amplitudes: f.amplitudes,
                tags,
            }),
        }
    }
    // Leddar frames of one time (after rounding) would be duplicates in the dataset.
    for w in led.windows(2) {
        if w[0].session == w[1].session && w[0].timestamp_ms >= w[1].timestamp_ms {
            return Err(Error::invalid(
                out,
                0,
                "leddar",
                format!(
                    "Leddar frame times must increase: {:?} ms after {:?} ms",
                    w[1].timestamp_ms, w[0].timestamp_ms
                ),
            ));
        }
    }
    if cam.is_empty() && led.is_empty() {
        return Err(Error::Dataset {
            path: out.to_path_buf(),
            message: format!(
                "no frame lies in a label range ({camera_unlabelled} camera and \
                 {leddar_unlabelled} Leddar frames left out): check the labels' sessions and \
                 times (camera clock, ms) and --leddar-offset-ms"
            ),
        });
    }
    let sessions: BTreeSet<String> = cam
        .iter()
        .filter_map(|(_, c)| c.session.clone())
        .chain(led.iter().filter_map(|l| l.session.clone()))
        .collect();

    // Merge with an existing dataset: its sessions must not come again.
    let (meta, old_cam, old_led) = match &existing {
        Some(e) => {
            for s in &sessions {
                if e.sessions.contains(s) {
                    return Err(Error::invalid(
                        out.join(DATASET_TOML),
                        0,
                        "session",
                        format!(
                            "session `{s}` is already in this dataset: choose another --session"
                        ),
                    ));
                }
            }
            (e.meta.clone(), e.camera.clone(), e.leddar.clone())
        }
        None => (
            DatasetToml {
                spec_version: SPEC_VERSION,
                name: opts.name.clone().unwrap_or_else(|| {
                    out.file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "imported".into())
                }),
                description: Some("walker recordings imported by `curbfuse import`".into()),
                leddar: (!led.is_empty()).then(|| opts.geometry.clone()),
                ljr: Vec::new(),
                leddar_sessions: Vec::new(),
            },
            Vec::new(),
            Vec::new(),
        ),
    };
    let mut meta = meta;
    if meta.leddar.is_none() && !led.is_empty() {
        meta.leddar = Some(opts.geometry.clone());
    }

    // The pairing check and train will make of this import's frames.
    let new_cam: Vec<CameraRecord> = cam.iter().map(|(_, c)| c.clone()).collect();
    let pairing = if !new_cam.is_empty() && !led.is_empty() {
        let ds = Dataset {
            root: out.to_path_buf(),
            meta: meta.clone(),
            camera: Some(new_cam.clone()),
            leddar: Some(led.clone()),
            warnings: Vec::new(),
        };
        let p = pair_with(
            &ds,
            PairingMode::Synchronized {
                tolerance_ms: opts.tolerance_ms,
            },
            PairOptions {
                seed: 0,
                val_fraction: curb_data::split::DEFAULT_VAL_FRACTION,
            },
        )?;
        Some(p.stats)
    } else {
        None
    };

    // Write: a fresh dataset in a temp folder beside `out`; a merge into `out`'s temp folder.
    let work = temp_sibling(out)?;
    let res = (|| -> Result<()> {
        let total = cam.len() as u64;
        for (k, (i, rec)) in cam.iter().enumerate() {
            let dst = work.join(&rec.path);
            if let Some(d) = dst.parent() {
                std::fs::create_dir_all(d).at(d)?;
            }
            write_image(&streams.camera[*i], &dst)?;
            progress(k as u64 + 1, total);
        }
        let all_cam: Vec<CameraRecord> = old_cam
            .iter()
            .cloned()
            .chain(new_cam.iter().cloned())
            .collect();
        let all_led: Vec<LeddarRecord> =
            old_led.iter().cloned().chain(led.iter().cloned()).collect();
        if !all_cam.is_empty() {
            let tags = tag_columns(all_cam.iter().map(|c| &c.tags));
            let mut w = CameraCsvWriter::create(&work, &tags)?;
            for c in &all_cam {
                w.write(c)?;
            }
            w.finish()?;
        }
        if !all_led.is_empty() {
            let tags = tag_columns(all_led.iter().map(|l| &l.tags));
            let amps = all_led.iter().any(|l| l.amplitudes.is_some());
            let mut w = LeddarCsvWriter::create(&work, amps, &tags)?;
            for l in &all_led {
                w.write(l)?;
            }
            w.finish()?;
        }
        curb_data::write_dataset_toml(&work, &meta)?;
        Ok(())
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_dir_all(&work);
        return Err(e);
    }
    let both = |labels: &mut dyn Iterator<Item = Label>| {
        let mut seen = [false; 2];
        let mut any = false;
        for l in labels {
            seen[l.index()] = true;
            any = true;
        }
        !any || seen == [true, true]
    };
    let both_classes = both(&mut old_cam.iter().chain(&new_cam).map(|c| c.label))
        && both(&mut old_led.iter().chain(&led).map(|l| l.label));
    // A new dataset with both classes must pass `check`'s validation before it lands (an
    // addition's old rows were validated when read, its new sessions cannot clash with them).
    if both_classes
        && existing.is_none()
        && let Err(e) = Dataset::open(&work)
    {
        let _ = std::fs::remove_dir_all(&work);
        return Err(e);
    }
    commit(&work, out, existing.is_some(), &sessions)?;
    let mut per_label = [0usize; 2];
    for c in &new_cam {
        per_label[c.label.index()] += 1;
    }
    for l in &led {
        per_label[l.label.index()] += 1;
    }
    Ok(ImportReport {
        out: out.to_path_buf(),
        offset_ms,
        offset_derived,
        camera_written: new_cam.len(),
        camera_unlabelled,
        leddar_written: led.len(),
        leddar_unlabelled,
        per_label,
        sessions: sessions.into_iter().collect(),
        pairing,
        merged: existing.is_some(),
        both_classes,
    })
}

fn tag_columns<'a>(tags: impl Iterator<Item = &'a Tags>) -> Vec<String> {
    let mut s = BTreeSet::new();
    for t in tags {
        s.extend(t.keys().cloned());
    }
    s.into_iter().collect()
}

fn write_image(f: &CameraFrame, dst: &Path) -> Result<()> {
    match &f.image {
        ImageData::File(src) => {
            // Decode once: a corrupt image is refused with its own name, before anything lands.
            image::ImageReader::open(src)
                .at(src)?
                .with_guessed_format()
                .at(src)?
                .decode()
                .map_err(|e| Error::Image {
                    path: src.clone(),
                    message: e.to_string(),
                })?;
            std::fs::copy(src, dst).at(dst)?;
        }
        ImageData::Encoded { bytes, .. } => {
            std::fs::write(dst, bytes).at(dst)?;
        }
    }
    Ok(())
}

/// An existing dataset an import adds to.
struct Existing {
    meta: DatasetToml,
    camera: Vec<CameraRecord>,
    leddar: Vec<LeddarRecord>,
    sessions: BTreeSet<String>,
}

fn existing_dataset(out: &Path, exist_ok: bool) -> Result<Option<Existing>> {
    if !out.exists() {
        return Ok(None);
    }
    if !out.is_dir() {
        return Err(Error::Dataset {
            path: out.to_path_buf(),
            message: "the output exists and is not a directory".into(),
        });
    }
    let empty = std::fs::read_dir(out).at(out)?.next().is_none();
    if !exist_ok {
        return Err(Error::Dataset {
            path: out.to_path_buf(),
            message: "the output directory exists; pass --exist-ok to add this recording to \
                      the dataset in it"
                .into(),
        });
    }
    if empty {
        return Ok(None);
    }
    let toml_path = out.join(DATASET_TOML);
    if !toml_path.is_file() {
        return Err(Error::Dataset {
            path: out.to_path_buf(),
            message: "the output directory holds files but no dataset.toml; import into an \
                      empty folder or a walker dataset"
                .into(),
        });
    }
    let meta = curb_data::read::read_dataset_toml(&toml_path)?;
    if !meta.ljr.is_empty() {
        return Err(Error::invalid(
            &toml_path,
            0,
            "ljr",
            "this dataset reads its Leddar frames from [[ljr]] records; an import adds to \
             leddar.csv, so import into another folder",
        ));
    }
    let max_range = meta
        .leddar
        .as_ref()
        .map_or(f64::INFINITY, |g| g.max_range_m);
    let cam_path = out.join(CAMERA_CSV);
    let camera = if cam_path.is_file() {
        let f = std::fs::File::open(&cam_path).at(&cam_path)?;
        curb_data::read::parse_camera_csv(f, &cam_path, Some(out))?
    } else {
        Vec::new()
    };
    let led_path = out.join(LEDDAR_CSV);
    let leddar = if led_path.is_file() {
        let f = std::fs::File::open(&led_path).at(&led_path)?;
        curb_data::read::parse_leddar_csv(f, &led_path, max_range)?.0
    } else {
        Vec::new()
    };
    let sessions = camera
        .iter()
        .filter_map(|c| c.session.clone())
        .chain(leddar.iter().filter_map(|l| l.session.clone()))
        .collect();
    Ok(Some(Existing {
        meta,
        camera,
        leddar,
        sessions,
    }))
}

fn temp_sibling(out: &Path) -> Result<PathBuf> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).at(parent)?;
    let work = parent.join(format!(".{name}.import-{}", std::process::id()));
    if work.exists() {
        std::fs::remove_dir_all(&work).at(&work)?;
    }
    std::fs::create_dir_all(&work).at(&work)?;
    Ok(work)
}

/// Put the finished `work` folder in place: rename it to `out` (new dataset), or move its
/// session image folders into `out/images/` and replace the CSVs and dataset.toml atomically.
fn commit(work: &Path, out: &Path, merge: bool, sessions: &BTreeSet<String>) -> Result<()> {
    let res = (|| -> Result<()> {
        if !merge {
            if out.is_dir() {
                // An empty folder (checked before): replace it.
                std::fs::remove_dir(out).at(out)?;
            }
            return Ok(std::fs::rename(work, out).at(out)?);
        }
        for s in sessions {
            let src = work.join("images").join(s);
            if src.is_dir() {
                let dst = out.join("images").join(s);
                if dst.exists() {
                    return Err(Error::Dataset {
                        path: dst,
                        message: "an image folder of this session exists already".into(),
                    });
                }
                std::fs::create_dir_all(out.join("images")).at(out.join("images"))?;
                std::fs::rename(&src, &dst).at(&dst)?;
            }
        }
        for f in [CAMERA_CSV, LEDDAR_CSV, DATASET_TOML] {
            let p = work.join(f);
            if p.is_file() {
                let bytes = std::fs::read(&p).at(&p)?;
                write_atomic(&out.join(f), &bytes)?;
            }
        }
        let _ = std::fs::remove_dir_all(work);
        Ok(())
    })();
    if res.is_err() {
        let _ = std::fs::remove_dir_all(work);
    }
    res
}
