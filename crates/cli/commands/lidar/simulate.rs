//! `curbfuse lidar simulate`: synthetic scans with ground-truth curb lines.
use std::path::PathBuf;

use curb_lidar::cloud::LaserTable;
use curb_lidar::sim::{self, SceneKind, SceneMix, SensorModel};

use super::{SensorArgs, lidar_err, table};
use crate::bad_input;
use crate::progress::Progress;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SceneArg {
    Urban,
    Highway,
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

/// Run `lidar simulate`.
pub(super) fn simulate(a: SimArgs) -> anyhow::Result<()> {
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
