//! Writing a simulated walker-dataset v1 directory: `dataset.toml` (with domain variety, each
//! walk's Leddar mounting in `[[leddar_sessions]]`), `simulate.toml` (generator,
//! scene-model version [`crate::SIM_VERSION`], seed and resolved config, for reproduction),
//! `images/*.png`, `camera.csv`, `leddar.csv`.
//!
//! Frames are made in chunks of `chunk_frames`, in parallel with rayon (each worker renders and
//! writes its PNGs), then the chunk's CSV rows are written in frame order, so memory stays bounded
//! and the output is identical whatever the thread count.
use std::path::{Path, PathBuf};
use std::time::Instant;

use curb_data::{
    CameraCsvWriter, CameraRecord, DatasetToml, Label, LeddarCsvWriter, LeddarRecord, SPEC_VERSION,
    SessionLeddar, write_dataset_toml,
};
use curb_fs::AtPath;
use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use rayon::prelude::*;
use serde::Serialize;

use crate::camera::Scratch;
use crate::config::SimConfig;
use crate::error::{Error, Result};
use crate::{SimFrame, Simulator, TAG_COLUMNS};

/// What [`simulate`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSummary {
    /// Frames per stream.
    pub frames: u64,
    /// Positive camera frames.
    pub positives: u64,
    /// Negative camera frames.
    pub negatives: u64,
    /// Sessions per stream.
    pub sessions: u64,
    /// Whether the streams were written as separate walks.
    pub unpaired: bool,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Time of the first frame of walk 0, milliseconds (an arbitrary fixed epoch).
const EPOCH_MS: i64 = 1_700_000_000_000;
/// Pause between two walks, milliseconds.
const WALK_GAP_MS: i64 = 60_000;
/// Offset of the unpaired Leddar recording's clock, milliseconds.
const UNPAIRED_LEDDAR_OFFSET_MS: i64 = 86_400_000;
/// Seed offset that makes the unpaired Leddar stream's walks differ from the camera's.
const UNPAIRED_LEDDAR_SEED: u64 = 0x1edd_a500_0000_0001;

#[derive(Serialize)]
struct Provenance<'a> {
    generator: String,
    sim_version: u32,
    seed: u64,
    frames: u64,
    config: &'a SimConfig,
}

/// Refuse a non-empty `out` unless `exist_ok`.
pub fn check_out_dir(out: &Path, exist_ok: bool) -> Result<()> {
    if out.exists() && !out.is_dir() {
        return Err(Error::OutNotDir {
            path: out.to_path_buf(),
        });
    }
    match std::fs::read_dir(out) {
        Ok(mut it) => {
            if it.next().is_some() && !exist_ok {
                return Err(Error::OutDirNotEmpty {
                    path: out.to_path_buf(),
                });
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(curb_fs::IoError::new(out, e).into()),
    }
}

fn session_name(prefix: &str, s: u64) -> String {
    format!("{prefix}{s:04}")
}

fn timestamp(cfg: &SimConfig, f: &SimFrame) -> i64 {
    let per = i64::from(cfg.frames_per_session);
    let dt = i64::from(cfg.frame_interval_ms);
    EPOCH_MS
        + f.place.session as i64 * (per * dt + WALK_GAP_MS)
        + i64::from(f.place.frame_in_session) * dt
}

/// Deterministic offset in [-j, j] ms of a frame's Leddar timestamp (sensor clocks are not
/// triggered together).
fn leddar_jitter(seed: u64, index: u64, j: u32) -> i64 {
    if j == 0 {
        return 0;
    }
    let mut z = seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z % (2 * u64::from(j) + 1)) as i64 - i64::from(j)
}

/// Round to the sensor's resolution so the CSV stays short (1 mm, amplitudes 0.1): rounded in
/// f64, so the f32 is the one nearest the decimal and prints as e.g. `1.68`.
fn round_to(v: f32, per_unit: f64) -> f32 {
    ((f64::from(v) * per_unit).round() / per_unit) as f32
}

fn encode_png(
    w: u32,
    h: u32,
    rgb: bool,
    pixels: &[u8],
    out: &mut Vec<u8>,
) -> std::result::Result<(), String> {
    out.clear();
    let enc = PngEncoder::new_with_quality(&mut *out, CompressionType::Fast, FilterType::Sub);
    let color = if rgb {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    enc.write_image(pixels, w, h, color)
        .map_err(|e| e.to_string())
}

struct Row {
    camera: Option<CameraRecord>,
    leddar: Option<LeddarRecord>,
    label: Label,
}

struct Worker {
    scratch: Scratch,
    pixels: Vec<u8>,
    png: Vec<u8>,
}

/// Simulate `frames` frames per stream from `seed` into `out` (created if needed; existing files
/// of the same names are overwritten — call [`check_out_dir`] first to refuse a non-empty dir).
/// `progress(done)` is called after each chunk with the frames finished so far.
pub fn simulate(
    cfg: &SimConfig,
    out: &Path,
    frames: u64,
    seed: u64,
    progress: &mut dyn FnMut(u64),
) -> Result<SimSummary> {
    let start = Instant::now();
    let sim = Simulator::new(cfg.clone())?;
    let images = out.join("images");
    std::fs::create_dir_all(&images).at(&images)?;
    let mode = if cfg.unpaired { "unpaired" } else { "paired" };
    let (led_prefix, led_seed) = if cfg.unpaired {
        ("led", seed ^ UNPAIRED_LEDDAR_SEED)
    } else {
        ("s", seed)
    };
    // With domain variety every walk has its own Leddar mounting.
    let sessions = frames.div_ceil(u64::from(cfg.frames_per_session.max(1)));
    let leddar_sessions = if cfg.variety.enabled {
        (0..sessions)
            .map(|s| SessionLeddar {
                session: session_name(led_prefix, s),
                leddar: crate::variety::session_geometry(cfg, led_seed, s),
            })
            .collect()
    } else {
        Vec::new()
    };
    let meta = DatasetToml {
        spec_version: SPEC_VERSION,
        name: cfg.name.clone(),
        description: Some(format!(
            "curb-sim {}: {frames} frames, seed {seed}, {mode} streams (see simulate.toml)",
            env!("CARGO_PKG_VERSION")
        )),
        leddar: Some(cfg.leddar.geometry()),
        ljr: Vec::new(),
        leddar_sessions,
    };
    write_dataset_toml(out, &meta)?;
    let prov = Provenance {
        generator: format!("curb-sim {}", env!("CARGO_PKG_VERSION")),
        sim_version: crate::SIM_VERSION,
        seed,
        frames,
        config: cfg,
    };
    let prov_text = toml::to_string_pretty(&prov).map_err(|e| {
        curb_config::ConfigError::new("", format!("cannot write simulate.toml: {e}"))
    })?;
    let prov_path = out.join("simulate.toml");
    std::fs::write(&prov_path, prov_text).at(&prov_path)?;

    let tags: Vec<String> = TAG_COLUMNS.iter().map(|s| s.to_string()).collect();
    let mut cam_w = CameraCsvWriter::create(out, &tags)?;
    let mut led_w = LeddarCsvWriter::create(out, cfg.write_amplitudes, &tags)?;
    let width = ((frames.max(1) - 1).to_string().len()).max(6);
    let cam_prefix = if cfg.unpaired { "cam" } else { "s" };
    let (w, h, rgb) = (
        sim.camera().width as u32,
        sim.camera().height as u32,
        sim.camera().rgb,
    );
    let chunk = u64::from(cfg.chunk_frames.max(1));
    let mut positives = 0u64;
    let mut done = 0u64;
    let mut c0 = 0u64;
    while c0 < frames {
        let c1 = (c0 + chunk).min(frames);
        let rows: Vec<Result<Row>> = (c0..c1)
            .into_par_iter()
            .map_init(
                || Worker {
                    scratch: Scratch::default(),
                    pixels: Vec::new(),
                    png: Vec::new(),
                },
                |wk, i| -> Result<Row> {
                    let cf = sim.frame_parts(seed, i, true, &mut wk.scratch, &mut wk.pixels);
                    let rel = PathBuf::from(format!("images/{i:0width$}.png"));
                    let path = out.join(&rel);
                    encode_png(w, h, rgb, &wk.pixels, &mut wk.png).map_err(|message| {
                        Error::Image {
                            path: path.clone(),
                            message,
                        }
                    })?;
                    std::fs::write(&path, &wk.png).at(&path)?;
                    let cam_ts = timestamp(cfg, &cf);
                    let camera = CameraRecord {
                        line: 0,
                        path: rel,
                        label: cf.label,
                        session: Some(session_name(cam_prefix, cf.place.session)),
                        timestamp_ms: Some(cam_ts),
                        split: None,
                        tags: cf.tags.clone(),
                    };
                    let lf = if cfg.unpaired {
                        sim.frame_parts(led_seed, i, false, &mut wk.scratch, &mut wk.pixels)
                    } else {
                        cf.clone()
                    };
                    let led_ts = if cfg.unpaired {
                        timestamp(cfg, &lf) + UNPAIRED_LEDDAR_OFFSET_MS
                    } else {
                        cam_ts + leddar_jitter(seed, i, cfg.leddar_jitter_ms)
                    };
                    let mut distances = lf.leddar.distances;
                    for d in distances.iter_mut().flatten() {
                        *d = round_to(*d, 1000.0).max(0.0);
                    }
                    let leddar = LeddarRecord {
                        line: 0,
                        label: lf.label,
                        session: Some(session_name(led_prefix, lf.place.session)),
                        timestamp_ms: Some(led_ts),
                        split: None,
                        distances,
                        amplitudes: cfg
                            .write_amplitudes
                            .then(|| lf.leddar.amplitudes.map(|a| round_to(a, 10.0))),
                        tags: lf.tags,
                    };
                    Ok(Row {
                        camera: Some(camera),
                        leddar: Some(leddar),
                        label: cf.label,
                    })
                },
            )
            .collect();
        for row in rows {
            let row = row?;
            if row.label == Label::Positive {
                positives += 1;
            }
            if let Some(c) = &row.camera {
                cam_w.write(c)?;
            }
            if let Some(l) = &row.leddar {
                led_w.write(l)?;
            }
        }
        done = c1;
        progress(done);
        c0 = c1;
    }
    cam_w.finish()?;
    led_w.finish()?;
    let per = u64::from(cfg.frames_per_session);
    Ok(SimSummary {
        frames: done,
        positives,
        negatives: done - positives,
        sessions: done.div_ceil(per),
        unpaired: cfg.unpaired,
        seconds: start.elapsed().as_secs_f64(),
    })
}
