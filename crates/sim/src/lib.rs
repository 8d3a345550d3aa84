//! Walker simulator: Leddar M16 ray physics and a pinhole camera renderer of the same scene,
//! written out as a walker-dataset v1 directory.
//!
//! - [`SimConfig`] holds every knob (TOML, defaults, range checks).
//! - [`simulate_frame`] / [`Simulator::frame`] make one frame: image, Leddar reading, label, tags
//!   and the [`FrameTruth`] (step height/distance, outlier channels) for geometry evaluation.
//! - [`simulate`] writes a dataset (paired or unpaired streams), rayon-parallel and chunked.
//!
//! Every frame is a pure function of (config, seed, frame index), so the output does not depend
//! on the thread count.

pub mod camera;
pub mod config;
pub mod dataset;
pub mod error;
pub mod leddar;
pub mod scene;
pub mod trace;
pub mod variety;

use curb_data::{Label, N_CHANNELS, Tags};
use image::DynamicImage;

pub use camera::{Camera, Scratch};
pub use config::{
    CameraConfig, LeddarConfig, NegativeWeights, SceneConfig, SimConfig, VarietyConfig,
};
pub use dataset::{SimSummary, check_out_dir, simulate};
pub use error::{Error, Result};
pub use leddar::{LeddarReading, LeddarTruth};
pub use scene::{FramePlace, Light, Pavement, Scene, SceneKind, Surface};
pub use variety::{SessionSetup, session_geometry, session_setup};

/// Version of the scene model: raised whenever the same config and seed make different frames
/// (2: poles and pedestrians stand clear of the walker's path). Caches of simulated data key on it.
pub const SIM_VERSION: u32 = 2;

/// The tag columns every simulated dataset carries, in column order.
pub const TAG_COLUMNS: [&str; 7] = [
    "scene", "light", "wet", "surface", "leaves", "obstacle", "blur",
];

/// Ground truth of one frame, for measuring geometry estimators (iGPR) against.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// The scene segment's kind (decides the label).
    pub kind: SceneKind,
    /// A road curb crosses the walking direction ahead (at any distance).
    pub curb_present: bool,
    /// Drop of the edge (curb or step) crossing the walking direction ahead, metres; positive =
    /// the far side is lower; 0 when there is no such edge (driveways have no drop).
    pub step_height_m: f32,
    /// Distance along the walking direction from the ground point below the Leddar to that edge,
    /// metres; `None` when no edge with a drop crosses the walking direction ahead.
    pub step_distance_m: Option<f32>,
    /// Angle between the walking direction and the edge normal, degrees (0 = head-on).
    pub approach_deg: Option<f32>,
    /// Distance along the walking direction to a wall ahead, metres.
    pub wall_distance_m: Option<f32>,
    /// Channels whose reported distance is not a point of the ground profile: spurious returns,
    /// echoes off vegetation and litter, and hits on walls and obstacles (no-echo channels are
    /// not outliers).
    pub outlier: [bool; N_CHANNELS],
    /// Per-channel Leddar truth (true ranges, surfaces hit, spurious, no-echo, sensor pose).
    pub leddar: LeddarTruth,
}

/// One simulated frame: both sensors' views of the same scene.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// Global frame index.
    pub index: u64,
    /// Walk (session) and frame within it.
    pub place: FramePlace,
    /// Frame label.
    pub label: Label,
    /// Condition tags (keys = [`TAG_COLUMNS`]).
    pub tags: Tags,
    /// The camera image (gray or RGB, as configured); `None` when not rendered.
    pub image: Option<DynamicImage>,
    /// The Leddar reading.
    pub leddar: LeddarReading,
    /// Ground truth.
    pub truth: FrameTruth,
    /// The scene both sensors saw.
    pub scene: Scene,
}

/// A configured simulator: the camera rays are computed once here.
#[derive(Debug, Clone)]
pub struct Simulator {
    cfg: SimConfig,
    camera: Camera,
}

impl Simulator {
    /// Check the configuration and precompute the camera.
    pub fn new(cfg: SimConfig) -> Result<Self> {
        cfg.check()?;
        let camera = Camera::new(&cfg.camera);
        Ok(Simulator { cfg, camera })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The camera (the configured one; with domain variety each walk has its own).
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The Leddar mounting of walk `session` of the walks drawn from `seed` (the configured one
    /// unless domain variety is on).
    pub fn leddar_geometry(&self, seed: u64, session: u64) -> curb_data::LeddarGeometry {
        variety::session_geometry(&self.cfg, seed, session)
    }

    /// Frame `index` of the walks drawn from `seed`, with the image.
    pub fn frame(&self, seed: u64, index: u64) -> SimFrame {
        let mut scratch = Scratch::default();
        let mut pixels = Vec::new();
        let mut f = self.frame_parts(seed, index, true, &mut scratch, &mut pixels);
        let (w, h) = (self.camera.width as u32, self.camera.height as u32);
        f.image = if self.camera.rgb {
            image::RgbImage::from_raw(w, h, pixels).map(DynamicImage::ImageRgb8)
        } else {
            image::GrayImage::from_raw(w, h, pixels).map(DynamicImage::ImageLuma8)
        };
        f
    }

    /// Frame `index` without allocating an image: the pixels (when `render`) go to `pixels`
    /// (row-major, [`Camera::channels`] bytes per pixel); `image` is left `None`.
    pub fn frame_parts(
        &self,
        seed: u64,
        index: u64,
        render: bool,
        scratch: &mut Scratch,
        pixels: &mut Vec<u8>,
    ) -> SimFrame {
        let place = scene::place(&self.cfg, index);
        let (scene, leddar, lt) = match variety::session_setup(&self.cfg, seed, place.session) {
            None => {
                let (scene, mut rng) = scene::frame_scene(&self.cfg, seed, index);
                let (leddar, lt) = leddar::simulate_leddar(&self.cfg.leddar, &scene, &mut rng);
                if render {
                    self.camera.render(&scene, &mut rng, scratch, pixels);
                }
                (scene, leddar, lt)
            }
            Some(setup) => {
                let cfg = setup.config(&self.cfg);
                let (mut scene, mut rng) = scene::frame_scene(&cfg, seed, index);
                scene.litter = setup.litter;
                scene.wet_reflectivity = setup.wet_reflectivity;
                let (leddar, lt) =
                    leddar::simulate_leddar_unit(&cfg.leddar, Some(&setup.unit), &scene, &mut rng);
                if render {
                    let cam = scratch
                        .take_camera(seed, place.session)
                        .unwrap_or_else(|| Camera::with_look(&cfg.camera, setup.look));
                    cam.render(&scene, &mut rng, scratch, pixels);
                    scratch.put_camera(seed, place.session, cam);
                }
                (scene, leddar, lt)
            }
        };
        let truth = truth_of(&scene, lt);
        let tags = tags_of(&scene);
        SimFrame {
            index,
            place,
            label: scene.kind.label(),
            tags,
            image: None,
            leddar,
            truth,
            scene,
        }
    }
}

/// One frame from scratch: checks nothing and recomputes the camera rays, so prefer
/// [`Simulator`] for many frames. Deterministic in (`cfg`, `seed`, `index`).
///
/// ```
/// let cfg = curb_sim::SimConfig::default();
/// let f = curb_sim::simulate_frame(&cfg, 7, 0);
/// assert_eq!(f.image.map(|i| i.width()), Some(225));
/// assert_eq!(f.leddar.distances.len(), 16);
/// ```
pub fn simulate_frame(cfg: &SimConfig, seed: u64, index: u64) -> SimFrame {
    let sim = Simulator {
        cfg: cfg.clone(),
        camera: Camera::new(&cfg.camera),
    };
    sim.frame(seed, index)
}

fn truth_of(s: &Scene, lt: LeddarTruth) -> FrameTruth {
    let mut truth = FrameTruth {
        kind: s.kind,
        curb_present: false,
        step_height_m: 0.0,
        step_distance_m: None,
        approach_deg: None,
        wall_distance_m: None,
        outlier: [false; N_CHANNELS],
        leddar: lt,
    };
    if let Some(e) = &s.edge {
        truth.approach_deg = Some(e.n[1].atan2(e.n[0]).to_degrees());
        if e.n[0] > 1e-3 && e.d > 0.0 {
            let x = e.d / e.n[0];
            if e.beyond == scene::Beyond::Road {
                truth.curb_present = true;
            }
            if e.drop_m > 0.0 {
                truth.step_height_m = e.drop_m;
                truth.step_distance_m = Some(x);
            }
        }
    }
    if let Some(w) = &s.wall
        && w.n[0] > 1e-3
        && w.d > 0.0
    {
        truth.wall_distance_m = Some(w.d / w.n[0]);
    }
    for i in 0..N_CHANNELS {
        let l = &truth.leddar;
        truth.outlier[i] =
            l.spurious[i] || (!l.no_echo[i] && (l.litter[i] || !l.surface[i].is_ground()));
    }
    truth
}

fn tags_of(s: &Scene) -> Tags {
    let c = &s.cond;
    let vals = [
        s.kind.as_str(),
        c.light.as_str(),
        if c.wet { "wet" } else { "dry" },
        c.pavement.as_str(),
        if c.leaves > 0.0 { "leaves" } else { "none" },
        s.obstacle_tag,
        if s.blur_px > 0 { "blur" } else { "sharp" },
    ];
    TAG_COLUMNS
        .iter()
        .zip(vals)
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

#[cfg(test)]
mod tests;
