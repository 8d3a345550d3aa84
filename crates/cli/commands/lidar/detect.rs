//! `curbfuse lidar detect`: curb points in scans of any spinning sensor.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use curb_lidar::candidates::CurbPoint;
use curb_lidar::cloud::{self, LaserTable};
use curb_lidar::eval::{self, EvalParams};
use curb_lidar::pipeline::{self, DetectParams, Method, MountSpec, SensorChoice};
use curb_lidar::plot::{self, Bev};
use curb_lidar::sensor::{Mount, SensorKind};
use rayon::prelude::*;

use super::{ScanDir, SensorArgs, lidar_err, params, table, write};
use crate::bad_input;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum FormatArg {
    /// KITTI velodyne `.bin`: 4 float32 a point.
    Kitti,
    /// nuScenes `.pcd.bin`: 5 float32 a point (x, y, z, intensity, ring).
    Nuscenes,
    /// PCD: ascii, binary or binary_compressed.
    Pcd,
    /// CSV x,y,z[,intensity][,ring].
    Csv,
}

impl FormatArg {
    fn format(self) -> cloud::Format {
        match self {
            FormatArg::Kitti => cloud::Format::Kitti,
            FormatArg::Nuscenes => cloud::Format::Nuscenes,
            FormatArg::Pcd => cloud::Format::Pcd,
            FormatArg::Csv => cloud::Format::Csv,
        }
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Igpr,
    Ransac,
}

/// Arguments of `curbfuse lidar detect`.
#[derive(Debug, clap::Args)]
pub(super) struct DetectArgs {
    /// A scan file or a directory of scans (its `velodyne/` subdirectory when present).
    #[arg(long = "data", visible_alias = "in", value_name = "SCAN|DIR")]
    input: PathBuf,
    /// Output CSV (x,y,z,ring,height_above_road_m) for one scan, a directory for many; stdout
    /// when omitted for one scan.
    #[arg(long, value_name = "FILE|DIR")]
    out: Option<PathBuf>,
    /// Bird's-eye-view PNG (a directory of PNGs for a directory input).
    #[arg(long, value_name = "PNG|DIR")]
    plot: Option<PathBuf>,
    /// Side of the bird's-eye-view PNG, pixels.
    #[arg(long, default_value_t = 900, value_parser = clap::value_parser!(u32).range(200..=4000))]
    plot_size: u32,
    /// Road model feeding the candidate selector.
    #[arg(long, value_enum, default_value_t = MethodArg::Igpr)]
    method: MethodArg,
    /// Score one scan's curb points against reference points of it: a CSV with an `index`
    /// column (such as the road/sidewalk boundary of a labelled frame); correct within 0.3 m,
    /// recall over the reference's ring crossings, range ≤ 40 m. With a `kind` column
    /// (`road_side`, `sidewalk_side`) recall is also given over the crossings whose sidewalk side
    /// stands at least 5 cm above the road side (driveways and ramps left out).
    #[arg(long, value_name = "CSV")]
    reference: Option<PathBuf>,
    /// Read every scan as this format instead of by its name (`.pcd.bin` nuScenes, `.bin`
    /// KITTI, `.pcd`, `.csv`).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    #[command(flatten)]
    sensor: SensorArgs,
}

/// The pipeline's method for the option.
fn method(m: MethodArg) -> Method {
    match m {
        MethodArg::Igpr => Method::Igpr,
        MethodArg::Ransac => Method::Ransac,
    }
}

fn curbs_csv(curbs: &[CurbPoint]) -> String {
    let mut s = String::from("x,y,z,ring,height_above_road_m\n");
    for c in curbs {
        s.push_str(&format!(
            "{:.4},{:.4},{:.4},{},{:.4}\n",
            c.x, c.y, c.z, c.ring, c.height_above_road_m
        ));
    }
    s
}

/// What one scan gave.
struct ScanResult {
    line: String,
    curbs: usize,
}

fn mount_words(m: &Mount, spec: &MountSpec) -> String {
    let slope = m.slope[0].hypot(m.slope[1]).atan().to_degrees();
    format!(
        "mount {:.2} m ({}), roll {:.1}°, pitch {:.1}°{}{}",
        m.height_m,
        if spec.height_m.is_some() {
            "given"
        } else if m.ground_cells > 0 {
            "estimated"
        } else {
            "default"
        },
        m.roll_deg,
        m.pitch_deg,
        if m.tilt_deg() > 0.0 {
            " (levelled)"
        } else {
            ""
        },
        if slope >= 0.05 {
            format!(", ground slope {slope:.1}° followed")
        } else {
            String::new()
        }
    )
}

#[allow(clippy::too_many_arguments)]
fn detect_one(
    f: &Path,
    a: &DetectArgs,
    table: &LaserTable,
    p: &DetectParams,
    fit: &dyn curb_lidar::gp::GroundFit,
    m: Method,
    many: bool,
) -> anyhow::Result<ScanResult> {
    let c = cloud::read_cloud_as(f, a.format.map(FormatArg::format), table).map_err(lidar_err)?;
    let choice = SensorChoice::of(a.sensor.sensor, &c.points);
    let (kind, how) = (choice.kind(), choice.how());
    let p = choice.params(p);
    let spec = a.sensor.mount();
    let t0 = Instant::now();
    let (d, mount) = pipeline::detect_scan(&c.points, m, &p, fit, &spec);
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let stem = f
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scan".into());
    let base = stem
        .strip_suffix(".pcd.bin")
        .or_else(|| f.file_stem().and_then(|s| s.to_str()))
        .unwrap_or("scan")
        .to_string();
    let csv = curbs_csv(&d.curbs);
    match (&a.out, many) {
        (Some(o), true) => write(&o.join(format!("{base}.csv")), &csv)?,
        (Some(o), false) => write(o, &csv)?,
        (None, false) => out!("{csv}")?,
        (None, true) => {}
    }
    if let Some(pl) = &a.plot {
        let path = if many {
            pl.join(format!("{base}.png"))
        } else {
            pl.clone()
        };
        let title = format!(
            "{stem} — {} curb points ({}, {})",
            d.curbs.len(),
            m.name(),
            kind.map_or("sensor unknown", SensorKind::name)
        );
        // Drawn in the levelled frame the detector saw, the curbs where it found them.
        let mut pts = c.points.clone();
        mount.level_points(&mut pts);
        let curbs: Vec<CurbPoint> = d
            .curbs
            .iter()
            .map(|k| {
                let q = &pts[k.index];
                CurbPoint {
                    x: q.x,
                    y: q.y,
                    z: q.z,
                    ..*k
                }
            })
            .collect();
        let bev = Bev {
            points: &pts,
            obstacle: &d.obstacle,
            truth: &[],
            curbs: &curbs,
            correct: &[],
            title: &title,
            extent_m: 40.0,
        };
        plot::bev_png(&path, &bev, a.plot_size).map_err(lidar_err)?;
    }
    let score = match &a.reference {
        Some(r) => {
            let refs = eval::read_reference(r).map_err(lidar_err)?;
            if let Some(bad) = refs.iter().find(|q| q.index >= c.points.len()) {
                return Err(bad_input(anyhow::anyhow!(
                    "{}: index {} beyond the {} points of {}",
                    r.display(),
                    bad.index,
                    c.points.len(),
                    f.display()
                )));
            }
            let s = eval::score_reference(&d.curbs, &c.points, &refs, &EvalParams::default());
            let all = s.all;
            let stepped = s.stepped.map_or_else(String::new, |t| {
                format!(
                    "; crossings with a step of {:.0} cm or more: R {:.3} F {:.3} ({} of {} found)",
                    eval::REFERENCE_STEP_M * 100.0,
                    t.recall(),
                    t.f(),
                    t.found,
                    t.samples
                )
            });
            format!(
                "; against {}: P {:.3} R {:.3} F {:.3} ({} of {} detections within 0.3 m, {} of {} ring crossings found){stepped}",
                r.file_name().map_or_else(
                    || r.display().to_string(),
                    |n| n.to_string_lossy().into_owned()
                ),
                all.precision(),
                all.recall(),
                all.f(),
                all.correct,
                all.detections,
                all.found,
                all.samples
            )
        }
        None => String::new(),
    };
    let line = format!(
        "{}: {}; sensor {} ({how}), {}; {} curb points, {}/{} segments reliable, {:.1} ms ({}){score}",
        f.display(),
        c.summary(),
        kind.map_or("unknown", SensorKind::name),
        mount_words(&mount, &spec),
        d.curbs.len(),
        d.reliable_segments,
        d.segments,
        ms,
        m.name()
    );
    Ok(ScanResult {
        line,
        curbs: d.curbs.len(),
    })
}

/// Run `lidar detect`.
pub(super) fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let table = table(&a.sensor)?;
    let p = params(&a.sensor)?;
    let fit = curb_lidar::profile::default_fit(&p.profile).map_err(lidar_err)?;
    let m = method(a.method);
    let many = a.input.is_dir();
    if many && a.reference.is_some() {
        return Err(bad_input(anyhow::anyhow!(
            "--reference scores one scan: give --data a file"
        )));
    }
    let (files, skipped) = if many {
        let d = ScanDir::list(&a.input)?;
        let skipped = d.skipped();
        (d.scans, skipped)
    } else {
        (vec![a.input.clone()], String::new())
    };
    for dir in [&a.out, &a.plot].into_iter().flatten().filter(|_| many) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    if !many {
        let r = detect_one(&files[0], &a, &table, &p, &*fit, m, false)?;
        if a.out.is_some() {
            outln!("{}", r.line)?
        } else {
            eprintln!("{}", r.line)
        }
        return Ok(());
    }
    // Frames in parallel (one frame each per thread), reported in file order.
    let results: Vec<anyhow::Result<ScanResult>> = files
        .par_iter()
        .map(|f| detect_one(f, &a, &table, &p, &*fit, m, true))
        .collect();
    let mut total = 0usize;
    for r in results {
        let r = r?;
        total += r.curbs;
        outln!("{}", r.line)?;
    }
    outln!("{} scans, {} curb points{skipped}", files.len(), total)?;
    Ok(())
}
