//! `curbfuse lidar simulate`: synthetic scans with ground-truth curb lines.
use std::path::PathBuf;

use curb_lidar::cloud::LaserTable;
use curb_lidar::sim::{self, SceneKind, SceneMix, SensorModel};

use curb_lidar::sensor::SensorKind;

use super::{check_mount_height, lidar_err, read_table};
use crate::bad_input;
use crate::progress::Progress;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SceneArg {
    Urban,
    Highway,
    Residential,
    Mixed,
}

/// Arguments of `curbfuse lidar simulate`.
#[derive(Debug, clap::Args)]
pub(super) struct SimArgs {
    /// Output directory (velodyne/, truth/, scenes.json).
    #[arg(long)]
    out: PathBuf,
    /// Number of frames.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Base seed (same seed → same files).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scene family; `mixed` alternates urban and highway (`residential`: urban streets with
    /// driveways, a grass verge, garden walls and hedges).
    #[arg(long, value_enum, default_value_t = SceneArg::Mixed)]
    scene: SceneArg,
    /// Azimuth step, degrees: 0.18 (≈ HDL-64E at 10 Hz, ~120k points per scan), or that of
    /// --sensor.
    #[arg(long)]
    azimuth_step_deg: Option<f64>,
    /// Lasers spread evenly over the HDL-64E's +2°…−24.33° span (64: its own table).
    #[arg(long, conflicts_with_all = ["sensor", "laser_table"])]
    lasers: Option<usize>,
    /// Sensor model to simulate, with its laser table and azimuth step: hdl-64e, hdl-32e,
    /// vlp-16, vlp-32c, os-64, os-128 (default hdl-64e).
    #[arg(long, value_parser = super::parse_sensor)]
    sensor: Option<SensorKind>,
    /// Laser elevation table to simulate (one angle in degrees per line or comma-separated).
    #[arg(long, value_name = "FILE", conflicts_with = "sensor")]
    laser_table: Option<PathBuf>,
    /// Sensor height above the road, metres.
    #[arg(long, default_value_t = 1.73)]
    mount_height_m: f64,
}

/// Run `lidar simulate`.
pub(super) fn simulate(a: SimArgs) -> anyhow::Result<()> {
    if a.frames == 0 {
        return Err(bad_input(anyhow::anyhow!("--frames must be at least 1")));
    }
    let step = a
        .azimuth_step_deg
        .unwrap_or_else(|| a.sensor.map_or(0.18, SensorKind::azimuth_step_deg));
    if !(step > 0.0 && step <= 10.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--azimuth-step-deg must be in (0, 10]"
        )));
    }
    check_mount_height(a.mount_height_m)?;
    let table = match (&a.laser_table, a.sensor, a.lasers) {
        (Some(p), _, _) => read_table(p)?,
        (None, Some(k), _) => k.table(),
        (None, None, None | Some(64)) => LaserTable::hdl64e(),
        (None, None, Some(n)) if n >= 1 => LaserTable::uniform(n, -24.33, 2.0),
        (None, None, Some(_)) => {
            return Err(bad_input(anyhow::anyhow!("--lasers must be at least 1")));
        }
    };
    let sensor = SensorModel {
        table,
        azimuth_step_deg: step,
        mount_height_m: a.mount_height_m,
        ..SensorModel::default()
    };
    let mix = match a.scene {
        SceneArg::Urban => SceneMix::Urban,
        SceneArg::Highway => SceneMix::Highway,
        SceneArg::Residential => SceneMix::Residential,
        SceneArg::Mixed => SceneMix::Mixed,
    };
    let mut prog = Progress::new("simulate", a.frames as u64);
    let m = sim::write_dataset(&a.out, a.frames, a.seed, mix, &sensor, |i| {
        prog.set(i as u64, "")
    })
    .map_err(lidar_err)?;
    let secs = prog.finish();
    let count = |k: SceneKind| m.frames.iter().filter(|f| f.1 == k).count();
    let kinds: Vec<String> = [SceneKind::Urban, SceneKind::Highway, SceneKind::Residential]
        .into_iter()
        .filter(|&k| count(k) > 0 || k != SceneKind::Residential)
        .map(|k| format!("{} {}", count(k), k.name()))
        .collect();
    outln!(
        "wrote {} synthetic frames ({}) to {} in {:.1} s (seed {})",
        m.frames.len(),
        kinds.join(", "),
        a.out.display(),
        secs,
        a.seed
    )?;
    Ok(())
}
