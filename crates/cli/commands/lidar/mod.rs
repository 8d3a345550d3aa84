//! `curbfuse lidar`: 3D LiDAR curb detection — `simulate` synthetic HDL-64E-like scans with
//! ground truth, `detect` curb points in scans of any spinning sensor, `eval` precision/recall/F
//! of iGPR and the RANSAC baseline against ground truth, `params` the default parameter file.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use curb_lidar::candidates::CurbPoint;
use curb_lidar::cloud::{self, LaserTable};
use curb_lidar::eval::{self, Counts, EvalParams};
use curb_lidar::pipeline::{self, DetectParams, Method, MountSpec};
use curb_lidar::plot::{self, Bev};
use curb_lidar::sensor::{Mount, SensorKind};
use curb_lidar::sim::{self, SceneKind, SceneMix, SensorModel, Truth};
use rayon::prelude::*;

use crate::bad_input;
use crate::progress::Progress;

/// Arguments of `curbfuse lidar`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, clap::Subcommand)]
enum Cmd {
    /// Write synthetic scans (KITTI .bin) with ground-truth curb lines (JSON).
    Simulate(SimArgs),
    /// Detect curb points in a scan (.bin, .pcd, .csv) or a directory of scans.
    Detect(DetectArgs),
    /// Score iGPR and the RANSAC baseline against ground truth (a `lidar simulate` directory).
    Eval(EvalArgs),
    /// Print the default detection parameters as TOML (the format of `--params`).
    Params,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SceneArg {
    Urban,
    Highway,
    Mixed,
}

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

/// Sensor options shared by the subcommands.
#[derive(Debug, Clone, clap::Args)]
struct SensorArgs {
    /// Sensor model: hdl-64e, hdl-32e, vlp-16, vlp-32c, os-64, os-128; detected from the rings
    /// when omitted.
    #[arg(long, value_parser = parse_sensor)]
    sensor: Option<SensorKind>,
    /// Laser elevation table (one angle in degrees per line or comma-separated) for rings
    /// recovered from the elevation; default that of --sensor, else HDL-64E.
    #[arg(long, value_name = "FILE")]
    laser_table: Option<PathBuf>,
    /// Sensor height above the road, metres; estimated from the scan's ground when omitted
    /// (`simulate`: 1.73).
    #[arg(long)]
    mount_height_m: Option<f64>,
    /// Sensor roll, degrees (positive: left side down); estimated when omitted.
    #[arg(long, allow_hyphen_values = true)]
    roll_deg: Option<f64>,
    /// Sensor pitch, degrees (positive: nose up); estimated when omitted.
    #[arg(long, allow_hyphen_values = true)]
    pitch_deg: Option<f64>,
    /// Detection parameters (TOML; `curbfuse lidar params` prints the defaults).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
}

fn parse_sensor(s: &str) -> Result<SensorKind, String> {
    SensorKind::parse(s).ok_or_else(|| {
        format!(
            "unknown sensor {s:?} (one of {})",
            SensorKind::ALL.map(|k| k.name()).join(", ")
        )
    })
}

impl SensorArgs {
    fn mount(&self) -> MountSpec {
        MountSpec {
            height_m: self.mount_height_m,
            roll_deg: self.roll_deg,
            pitch_deg: self.pitch_deg,
        }
    }
}

#[derive(Debug, clap::Args)]
struct SimArgs {
    /// Output directory (velodyne/, truth/, scenes.json).
    #[arg(long)]
    out: PathBuf,
    /// Number of frames.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Base seed (same seed → same files).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scene family; `mixed` alternates urban and highway.
    #[arg(long, value_enum, default_value_t = SceneArg::Mixed)]
    scene: SceneArg,
    /// Azimuth step, degrees (0.18 ≈ HDL-64E at 10 Hz, ~120k points per scan).
    #[arg(long, default_value_t = 0.18)]
    azimuth_step_deg: f64,
    /// Lasers: 64 uses the HDL-64E table, other counts spread evenly over its +2°…−24.33° span.
    #[arg(long, default_value_t = 64)]
    lasers: usize,
    #[command(flatten)]
    sensor: SensorArgs,
}

#[derive(Debug, clap::Args)]
struct DetectArgs {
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
    /// recall over the reference's ring crossings, range ≤ 40 m.
    #[arg(long, value_name = "CSV")]
    reference: Option<PathBuf>,
    /// Read every scan as this format instead of by its name (`.pcd.bin` nuScenes, `.bin`
    /// KITTI, `.pcd`, `.csv`).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    #[command(flatten)]
    sensor: SensorArgs,
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// A `lidar simulate` directory (velodyne/*.bin + truth/*.json).
    #[arg(long)]
    data: PathBuf,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Bird's-eye-view PNG of the first frame (iGPR detections; black correct, red false).
    #[arg(long, value_name = "PNG")]
    plot: Option<PathBuf>,
    /// A detection is correct within this horizontal distance of a true curb line, metres.
    #[arg(long, default_value_t = 0.3)]
    tolerance_m: f64,
    /// Only detections and true samples within this range count, metres.
    #[arg(long, default_value_t = 40.0)]
    max_range_m: f64,
    #[command(flatten)]
    sensor: SensorArgs,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Simulate(a) => simulate(a),
        Cmd::Detect(a) => detect(a),
        Cmd::Eval(a) => evaluate(a),
        Cmd::Params => {
            out!("{}", curb_lidar::params::defaults_toml())?;
            Ok(())
        }
    }
}

fn lidar_err(e: curb_lidar::Error) -> anyhow::Error {
    if e.is_bad_input() {
        bad_input(e)
    } else {
        anyhow::Error::new(e)
    }
}

fn table(s: &SensorArgs) -> anyhow::Result<LaserTable> {
    match &s.laser_table {
        None => Ok(s.sensor.map_or_else(LaserTable::hdl64e, SensorKind::table)),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read", p.display()))
                .map_err(bad_input)?;
            LaserTable::parse(p, &text).map_err(lidar_err)
        }
    }
}

fn params(s: &SensorArgs) -> anyhow::Result<DetectParams> {
    let p = match &s.params {
        Some(f) => curb_lidar::params::read_params(f).map_err(lidar_err)?,
        None => DetectParams::default(),
    };
    if let Some(h) = s.mount_height_m
        && !(h > 0.0 && h < 10.0)
    {
        return Err(bad_input(anyhow::anyhow!(
            "--mount-height-m must be in (0, 10) m"
        )));
    }
    for (name, v) in [("--roll-deg", s.roll_deg), ("--pitch-deg", s.pitch_deg)] {
        if let Some(v) = v
            && (v.is_nan() || v.abs() > 30.0)
        {
            return Err(bad_input(anyhow::anyhow!("{name} must be within ±30°")));
        }
    }
    p.check().map_err(lidar_err)?;
    Ok(p)
}

fn method(m: MethodArg) -> Method {
    match m {
        MethodArg::Igpr => Method::Igpr,
        MethodArg::Ransac => Method::Ransac,
    }
}

fn simulate(a: SimArgs) -> anyhow::Result<()> {
    if a.frames == 0 {
        return Err(bad_input(anyhow::anyhow!("--frames must be at least 1")));
    }
    if !(a.azimuth_step_deg > 0.0 && a.azimuth_step_deg <= 10.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--azimuth-step-deg must be in (0, 10]"
        )));
    }
    let table = if a.sensor.laser_table.is_some() {
        table(&a.sensor)?
    } else if a.lasers == 64 {
        LaserTable::hdl64e()
    } else if a.lasers >= 1 {
        LaserTable::uniform(a.lasers, -24.33, 2.0)
    } else {
        return Err(bad_input(anyhow::anyhow!("--lasers must be at least 1")));
    };
    let sensor = SensorModel {
        table,
        azimuth_step_deg: a.azimuth_step_deg,
        mount_height_m: a.sensor.mount_height_m.unwrap_or(1.73),
        ..SensorModel::default()
    };
    let mix = match a.scene {
        SceneArg::Urban => SceneMix::Urban,
        SceneArg::Highway => SceneMix::Highway,
        SceneArg::Mixed => SceneMix::Mixed,
    };
    let mut prog = Progress::new("simulate", a.frames as u64);
    let m = sim::write_dataset(&a.out, a.frames, a.seed, mix, &sensor, |i| {
        prog.set(i as u64, "")
    })
    .map_err(lidar_err)?;
    let secs = prog.finish();
    let urban = m.frames.iter().filter(|f| f.1 == SceneKind::Urban).count();
    outln!(
        "wrote {} synthetic frames ({} urban, {} highway) to {} in {:.1} s (seed {})",
        m.frames.len(),
        urban,
        m.frames.len() - urban,
        a.out.display(),
        secs,
        a.seed
    )?;
    Ok(())
}

fn scan_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let d = if dir.join("velodyne").is_dir() {
        dir.join("velodyne")
    } else {
        dir.to_path_buf()
    };
    let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
        .with_context(|| format!("{}: cannot list", d.display()))
        .map_err(bad_input)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && cloud::is_cloud_file(p))
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(bad_input(anyhow::anyhow!(
            "{}: no .bin, .pcd or .csv scans",
            d.display()
        )));
    }
    Ok(v)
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

/// The sensor model for a scan: `--sensor`, else detected from its rings.
fn sensor_of(given: Option<SensorKind>, c: &cloud::Cloud) -> (Option<SensorKind>, &'static str) {
    match given {
        Some(k) => (Some(k), "given"),
        None => match SensorKind::detect(&c.points) {
            Some(k) => (Some(k), "detected"),
            None => (None, "unknown"),
        },
    }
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
    let (kind, how) = sensor_of(a.sensor.sensor, &c);
    let p = kind.map_or_else(|| p.clone(), |k| p.for_sensor(k));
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
            let idx = eval::read_reference(r).map_err(lidar_err)?;
            if let Some(&bad) = idx.iter().find(|&&i| i >= c.points.len()) {
                return Err(bad_input(anyhow::anyhow!(
                    "{}: index {bad} beyond the {} points of {}",
                    r.display(),
                    c.points.len(),
                    f.display()
                )));
            }
            let s = eval::score_reference(&d.curbs, &c.points, &idx, &EvalParams::default());
            format!(
                "; against {}: P {:.3} R {:.3} F {:.3} ({} of {} detections within 0.3 m, {} of {} ring crossings found)",
                r.file_name().map_or_else(
                    || r.display().to_string(),
                    |n| n.to_string_lossy().into_owned()
                ),
                s.precision(),
                s.recall(),
                s.f(),
                s.correct,
                s.detections,
                s.found,
                s.samples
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

fn detect(a: DetectArgs) -> anyhow::Result<()> {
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
    let files = if many {
        scan_files(&a.input)?
    } else {
        vec![a.input.clone()]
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
    outln!("{} scans, {} curb points", files.len(), total)?;
    Ok(())
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    cloud::write_atomic(path, text.as_bytes()).map_err(anyhow::Error::new)
}

#[derive(Default)]
struct Tally {
    frames: usize,
    igpr: Counts,
    ransac: Counts,
}

fn evaluate(a: EvalArgs) -> anyhow::Result<()> {
    let table = table(&a.sensor)?;
    let p = params(&a.sensor)?;
    let fit = curb_lidar::profile::default_fit(&p.profile).map_err(lidar_err)?;
    if !(a.tolerance_m > 0.0 && a.max_range_m > 0.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--tolerance-m and --max-range-m must be > 0"
        )));
    }
    let ep = EvalParams {
        tolerance_m: a.tolerance_m,
        max_range_m: a.max_range_m,
        ..EvalParams::default()
    };
    let files = scan_files(&a.data)?;
    let truth_dir = a.data.join("truth");
    // A simulated directory records its mount height: the detector is scored, not the
    // estimate of the mounting (unless the options say otherwise).
    let mut spec = a.sensor.mount();
    let manifest = a.data.join("scenes.json");
    if spec.height_m.is_none() && manifest.is_file() {
        let m: sim::Manifest = sim::read_json(&manifest).map_err(lidar_err)?;
        if let Some(h) = m.mount_height_m {
            spec = MountSpec {
                height_m: Some(h),
                roll_deg: Some(spec.roll_deg.unwrap_or(0.0)),
                pitch_deg: Some(spec.pitch_deg.unwrap_or(0.0)),
            };
        }
    }
    let mut all = Tally::default();
    let mut by: std::collections::BTreeMap<&'static str, Tally> = Default::default();
    let (mut pts, mut secs) = (0usize, 0f64);
    let mut synthetic = true;
    let mut prog = Progress::new("eval", files.len() as u64);
    for (k, f) in files.iter().enumerate() {
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tp = truth_dir.join(format!("{stem}.json"));
        let truth: Truth = sim::read_json(&tp).map_err(lidar_err)?;
        synthetic &= truth.synthetic;
        let c = cloud::read_cloud(f, &table).map_err(lidar_err)?;
        let t0 = Instant::now();
        let (di, _) = pipeline::detect_scan(&c.points, Method::Igpr, &p, &*fit, &spec);
        secs += t0.elapsed().as_secs_f64();
        pts += c.points.len();
        let (dr, _) = pipeline::detect_scan(&c.points, Method::Ransac, &p, &*fit, &spec);
        let (ci, cr) = (
            eval::score_frame(&di.curbs, &truth, &ep),
            eval::score_frame(&dr.curbs, &truth, &ep),
        );
        for t in [&mut all, by.entry(truth.scene.name()).or_default()] {
            t.frames += 1;
            t.igpr.add(&ci);
            t.ransac.add(&cr);
        }
        if k == 0
            && let Some(pl) = &a.plot
        {
            let correct = eval::correct_mask(&di.curbs, &truth, &ep);
            let title = format!(
                "{}{} {} — iGPR: P {:.2} R {:.2} F {:.2}",
                if truth.synthetic { "synthetic " } else { "" },
                truth.scene.name(),
                truth.layout,
                ci.precision(),
                ci.recall(),
                ci.f()
            );
            let bev = Bev {
                points: &c.points,
                obstacle: &di.obstacle,
                truth: &truth.polylines,
                curbs: &di.curbs,
                correct: &correct,
                title: &title,
                extent_m: a.max_range_m,
            };
            plot::bev_png(pl, &bev, 900).map_err(lidar_err)?;
        }
        prog.set(k as u64 + 1, "");
    }
    prog.finish();
    let pps = if secs > 0.0 { pts as f64 / secs } else { 0.0 };
    let label = if synthetic {
        "SYNTHETIC scans (simulated, not real data)"
    } else {
        "scans"
    };
    outln!(
        "{label}: curb points, correct within {} m of the true curb line; recall over visible ring crossings (found by a correct same-ring detection within {} m); range ≤ {} m; {} frames",
        a.tolerance_m,
        ep.recall_radius_m,
        a.max_range_m,
        all.frames
    )?;
    outln!(
        "{:<9} {:<7} {:>6} {:>9} {:>7} {:>7}",
        "scene",
        "method",
        "frames",
        "precision",
        "recall",
        "F"
    )?;
    let mut rows = vec![("all", &all)];
    rows.extend(by.iter().map(|(k, v)| (*k, v)));
    for (name, t) in &rows {
        for (mname, c) in [("igpr", &t.igpr), ("ransac", &t.ransac)] {
            outln!(
                "{:<9} {:<7} {:>6} {:>9.3} {:>7.3} {:>7.3}",
                name,
                mname,
                t.frames,
                c.precision(),
                c.recall(),
                c.f()
            )?;
        }
    }
    let threads = rayon::current_num_threads();
    outln!(
        "iGPR detect: {:.0} points/s, {:.1} ms/frame ({} threads, {} build)",
        pps,
        if all.frames > 0 {
            secs * 1e3 / all.frames as f64
        } else {
            0.0
        },
        threads,
        if cfg!(debug_assertions) {
            "dev-profile"
        } else {
            "release"
        }
    )?;
    if let Some(j) = &a.json {
        let by_scene: serde_json::Map<String, serde_json::Value> = by
            .iter()
            .map(|(k, t)| ((*k).to_string(), serde_json::json!({"igpr": t.igpr.to_json(), "ransac": t.ransac.to_json(), "frames": t.frames})))
            .collect();
        let v = serde_json::json!({
            "synthetic": synthetic,
            "note": if synthetic { "numbers from simulated scans (curbfuse lidar simulate), not real data" } else { "" },
            "tolerance_m": a.tolerance_m,
            "max_range_m": a.max_range_m,
            "recall_radius_m": ep.recall_radius_m,
            "igpr": all.igpr.to_json(),
            "ransac": all.ransac.to_json(),
            "by_scene": by_scene,
            "frames": all.frames,
            "points_per_s": pps,
            "threads": threads,
            "profile": if cfg!(debug_assertions) { "dev" } else { "release" },
        });
        let s = serde_json::to_string_pretty(&v)?;
        write(j, &s)?;
    }
    Ok(())
}
