//! `curbfuse lidar`: 3D LiDAR curb detection — `simulate` synthetic scans of any sensor model with
//! ground truth, `detect` curb points in scans of any spinning sensor, `eval` precision/recall/F
//! of iGPR and the RANSAC baseline against ground truth, `params` the default parameter file.
mod detect;
mod eval;
mod simulate;

use std::path::{Path, PathBuf};

use anyhow::Context;
use curb_lidar::cloud::{self, LaserTable};
use curb_lidar::pipeline::{DetectParams, MountSpec};
use curb_lidar::sensor::SensorKind;

use crate::bad_input;

/// Arguments of `curbfuse lidar`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, clap::Subcommand)]
enum Cmd {
    /// Write synthetic scans (KITTI .bin) with ground-truth curb lines (JSON).
    Simulate(simulate::SimArgs),
    /// Detect curb points in a scan (.bin, .pcd, .csv) or a directory of scans.
    Detect(detect::DetectArgs),
    /// Score iGPR and the RANSAC baseline against ground truth (a `lidar simulate` directory).
    Eval(eval::EvalArgs),
    /// Print the default detection parameters as TOML (the format of `--params`).
    Params,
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
    /// Sensor height above the road, metres; estimated from the scan's ground when omitted.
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

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Simulate(a) => simulate::simulate(a),
        Cmd::Detect(a) => detect::detect(a),
        Cmd::Eval(a) => eval::evaluate(a),
        Cmd::Params => {
            out!("{}", curb_lidar::params::defaults_toml())?;
            Ok(())
        }
    }
}

/// A curb-lidar error, marked bad input where it is.
fn lidar_err(e: curb_lidar::Error) -> anyhow::Error {
    if e.is_bad_input() {
        bad_input(e)
    } else {
        anyhow::Error::new(e)
    }
}

/// The laser elevation table of the sensor options.
fn table(s: &SensorArgs) -> anyhow::Result<LaserTable> {
    match &s.laser_table {
        None => Ok(s.sensor.map_or_else(LaserTable::hdl64e, SensorKind::table)),
        Some(p) => read_table(p),
    }
}

/// A laser elevation table file.
fn read_table(p: &Path) -> anyhow::Result<LaserTable> {
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("{}: cannot read", p.display()))
        .map_err(bad_input)?;
    LaserTable::parse(p, &text).map_err(lidar_err)
}

/// `--mount-height-m` lies in (0, 10) m.
fn check_mount_height(h: f64) -> anyhow::Result<()> {
    if h > 0.0 && h < 10.0 {
        Ok(())
    } else {
        Err(bad_input(anyhow::anyhow!(
            "--mount-height-m must be in (0, 10) m"
        )))
    }
}

/// The detection parameters of the sensor options, checked.
fn params(s: &SensorArgs) -> anyhow::Result<DetectParams> {
    let p = match &s.params {
        Some(f) => curb_lidar::params::read_params(f).map_err(lidar_err)?,
        None => DetectParams::default(),
    };
    if let Some(h) = s.mount_height_m {
        check_mount_height(h)?;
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

/// The scans of a directory (its `velodyne/` subdirectory when present), sorted, with the
/// reference CSVs beside them left out: a `.csv` whose header names an `index` column holds
/// labelled point indices for `--reference`, not points.
pub(crate) struct ScanDir {
    /// The scan files.
    pub(crate) scans: Vec<PathBuf>,
    /// The reference CSVs left out.
    pub(crate) references: Vec<PathBuf>,
}

impl ScanDir {
    /// List `dir`; a directory without scans is bad input.
    pub(crate) fn list(dir: &Path) -> anyhow::Result<ScanDir> {
        let d = if dir.join("velodyne").is_dir() {
            dir.join("velodyne")
        } else {
            dir.to_path_buf()
        };
        let mut files: Vec<PathBuf> = std::fs::read_dir(&d)
            .with_context(|| format!("{}: cannot list", d.display()))
            .map_err(bad_input)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && cloud::is_cloud_file(p))
            .collect();
        files.sort();
        let (references, scans): (Vec<PathBuf>, Vec<PathBuf>) =
            files.into_iter().partition(|p| is_reference_csv(p));
        if scans.is_empty() {
            return Err(bad_input(anyhow::anyhow!(
                "{}: no .bin, .pcd.bin, .pcd or .csv scans",
                d.display()
            )));
        }
        Ok(ScanDir { scans, references })
    }

    /// What was left out, for the report ("" when nothing).
    pub(crate) fn skipped(&self) -> String {
        if self.references.is_empty() {
            return String::new();
        }
        let names: Vec<String> = self
            .references
            .iter()
            .map(|p| {
                p.file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
            })
            .collect();
        format!(
            " ({} left out: a reference CSV with an `index` column, not a scan)",
            names.join(", ")
        )
    }
}

/// A `.csv` whose first line names an `index` column (a `--reference` file).
fn is_reference_csv(p: &Path) -> bool {
    use std::io::BufRead;
    let csv = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let Some(file) = csv.then(|| std::fs::File::open(p).ok()).flatten() else {
        return false;
    };
    let mut first = String::new();
    if std::io::BufReader::new(file).read_line(&mut first).is_err() {
        return false;
    }
    first.split(',').any(|t| t.trim() == "index")
}

/// Write a text file atomically.
fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    cloud::write_atomic(path, text.as_bytes()).map_err(anyhow::Error::new)
}
