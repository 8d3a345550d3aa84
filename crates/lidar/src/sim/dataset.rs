//! Frames and datasets: the per-frame seed, one simulated frame of a scene mix, and a directory
//! of KITTI `.bin` scans with JSON ground truth and a manifest.
use std::path::Path;

use curb_fs::AtPath;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::generate::random_scene;
use super::raycast::{Frame, SensorModel, scan};
use super::scene::{Polyline, SceneKind};
use crate::cloud::{write_atomic, write_kitti};
use crate::error::{Error, Result};

/// Which scene families `simulate` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneMix {
    /// Urban only.
    Urban,
    /// Highway only.
    Highway,
    /// Residential only.
    Residential,
    /// Alternate urban and highway.
    Mixed,
}

/// Ground-truth file of one frame (`truth/NNNNNN.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Truth {
    /// Always true: this frame is simulated.
    pub synthetic: bool,
    /// Scene family.
    pub scene: SceneKind,
    /// Layout.
    pub layout: String,
    /// Curb (or barrier) height, metres.
    pub curb_height_m: f64,
    /// Curb lines, sensor frame.
    pub polylines: Vec<Polyline>,
    /// Visible curb samples (x, y, ring).
    pub visible: Vec<[f64; 3]>,
    /// Frame seed.
    pub seed: u64,
    /// Points in the scan.
    pub points: usize,
}

/// Manifest of a simulated directory (`scenes.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Always true.
    pub synthetic: bool,
    /// Base seed.
    pub seed: u64,
    /// Frames: (stem, scene).
    pub frames: Vec<(String, SceneKind)>,
    /// Sensor: laser elevations, degrees.
    pub elevation_deg: Vec<f64>,
    /// Sensor: azimuth step, degrees.
    pub azimuth_step_deg: f64,
    /// Sensor height above the road at the vehicle, metres (absent in older directories).
    #[serde(default)]
    pub mount_height_m: Option<f64>,
}

/// Frame seed of frame `i` under base seed `seed`.
pub fn frame_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407u64.wrapping_mul(i as u64 + 1))
}

/// Simulate frame `i`.
pub fn simulate_frame(seed: u64, i: usize, mix: SceneMix, sensor: &SensorModel) -> Frame {
    let kind = match mix {
        SceneMix::Urban => SceneKind::Urban,
        SceneMix::Highway => SceneKind::Highway,
        SceneMix::Residential => SceneKind::Residential,
        SceneMix::Mixed => {
            if i.is_multiple_of(2) {
                SceneKind::Urban
            } else {
                SceneKind::Highway
            }
        }
    };
    let fs = frame_seed(seed, i);
    let mut rng = ChaCha8Rng::seed_from_u64(fs);
    let sc = random_scene(kind, &mut rng, sensor.mount_height_m);
    scan(&sc, sensor, fs ^ 0xA5A5)
}

/// Write `frames` simulated frames into `dir` (`velodyne/NNNNNN.bin`, `truth/NNNNNN.json`,
/// `scenes.json`); `progress(i)` is called after each frame.
pub fn write_dataset(
    dir: &Path,
    frames: usize,
    seed: u64,
    mix: SceneMix,
    sensor: &SensorModel,
    mut progress: impl FnMut(usize),
) -> Result<Manifest> {
    let vel = dir.join("velodyne");
    let tru = dir.join("truth");
    for d in [&vel, &tru] {
        std::fs::create_dir_all(d).at(d)?;
    }
    let mut m = Manifest {
        synthetic: true,
        seed,
        frames: Vec::new(),
        elevation_deg: sensor.table.elevation_deg.clone(),
        azimuth_step_deg: sensor.azimuth_step_deg,
        mount_height_m: Some(sensor.mount_height_m),
    };
    for i in 0..frames {
        let f = simulate_frame(seed, i, mix, sensor);
        let stem = format!("{i:06}");
        write_kitti(&vel.join(format!("{stem}.bin")), &f.points)?;
        let t = Truth {
            synthetic: true,
            scene: f.scene.kind,
            layout: f.scene.layout.clone(),
            curb_height_m: if f.scene.kind == SceneKind::Highway {
                f.scene.barrier_height_m
            } else {
                f.scene.curb_height_m
            },
            polylines: f.truth.clone(),
            visible: f.visible.clone(),
            seed: frame_seed(seed, i),
            points: f.points.len(),
        };
        write_json(&tru.join(format!("{stem}.json")), &t)?;
        m.frames.push((stem, f.scene.kind));
        progress(i + 1);
    }
    write_json(&dir.join("scenes.json"), &m)?;
    Ok(m)
}

/// Write `v` as pretty JSON atomically.
pub fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    let s = serde_json::to_vec_pretty(v).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        source: e,
    })?;
    write_atomic(path, &s)
}

/// Read a JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let b = std::fs::read(path).at(path)?;
    serde_json::from_slice(&b).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        source: e,
    })
}
