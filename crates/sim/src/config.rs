//! `SimConfig`: every knob of the simulator, read from TOML with defaults and range checks.
//!
//! | Key | Default | Purpose | Range |
//! |-----|---------|---------|-------|
//! | `name` | `curbfuse-sim` | dataset name in `dataset.toml` | non-empty |
//! | `frames_per_session` | 60 | frames of one simulated walk | 1..=100000 |
//! | `frame_interval_ms` | 100 | time between frames (10 Hz) | 1..=10000 |
//! | `leddar_jitter_ms` | 8 | max Leddar timestamp offset from the camera's (paired mode) | 0..=40 |
//! | `positive_fraction` | 0.5 | share of positive frames | 0.05..=0.95 |
//! | `chunk_frames` | 512 | frames simulated in parallel before their rows are written | 1..=65536 |
//! | `write_amplitudes` | true | write a01..a16 | |
//! | `unpaired` | false | write the two streams as separate walks (CLI `--unpaired`) | |
//! | `[camera]` | see [`CameraConfig`] | | |
//! | `[leddar]` | see [`LeddarConfig`] | | |
//! | `[scene]` | see [`SceneConfig`] | | |
//! | `[variety]` | off, see [`VarietyConfig`] | per-session camera and Leddar randomisation (CLI `--variety`) | |
use std::path::Path;

use curb_config::check::{int, int_interval, real, real_interval};
use curb_config::{ConfigError, Source};
use curb_fs::AtPath;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The whole simulator configuration (TOML; unknown keys are errors, missing keys take defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Dataset name written to `dataset.toml`.
    pub name: String,
    /// Frames per simulated walk (session).
    pub frames_per_session: u32,
    /// Time between consecutive frames of a walk, milliseconds.
    pub frame_interval_ms: u32,
    /// Largest offset of a Leddar timestamp from its camera frame's, milliseconds (paired mode).
    pub leddar_jitter_ms: u32,
    /// Target share of positive frames.
    pub positive_fraction: f64,
    /// Frames simulated in parallel before their CSV rows are written (bounds memory).
    pub chunk_frames: u32,
    /// Write the amplitude columns a01..a16.
    pub write_amplitudes: bool,
    /// Write camera and Leddar as separate walks with their own sessions and timestamps.
    pub unpaired: bool,
    /// Camera intrinsics, mounting and image effects.
    pub camera: CameraConfig,
    /// Leddar M16 mounting and signal model.
    pub leddar: LeddarConfig,
    /// Scene mix: curb geometry ranges, walker jitter, condition frequencies.
    pub scene: SceneConfig,
    /// Domain variety: per-session draws of what one camera and one Leddar unit fix (off by
    /// default; left out of the written config while it is the default).
    #[serde(skip_serializing_if = "VarietyConfig::is_default")]
    pub variety: VarietyConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            name: "curbfuse-sim".into(),
            frames_per_session: 60,
            frame_interval_ms: 100,
            leddar_jitter_ms: 8,
            positive_fraction: 0.5,
            chunk_frames: 512,
            write_amplitudes: true,
            unpaired: false,
            camera: CameraConfig::default(),
            leddar: LeddarConfig::default(),
            scene: SceneConfig::default(),
            variety: VarietyConfig::default(),
        }
    }
}

/// `[camera]`: a pinhole camera on the walker, pitched down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Write RGB instead of 8-bit gray.
    pub rgb: bool,
    /// Height of the optical centre above the pavement, metres.
    pub height_m: f64,
    /// Pitch of the optical axis below horizontal, degrees.
    pub pitch_deg: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Sensor noise standard deviation in daylight, fraction of full scale.
    pub noise: f64,
    /// Probability that a frame has motion blur.
    pub blur_probability: f64,
    /// Largest motion-blur length, pixels.
    pub max_blur_px: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: curb_data::IMAGE_SIZE as u32,
            height: curb_data::IMAGE_SIZE as u32,
            rgb: false,
            height_m: 1.0,
            pitch_deg: 35.0,
            hfov_deg: 70.0,
            noise: 0.015,
            blur_probability: 0.2,
            max_blur_px: 6,
        }
    }
}

/// `[leddar]`: Leddar M16 mounting (written to `dataset.toml`) and signal model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeddarConfig {
    /// Height of the sensor above the pavement, metres.
    pub mount_height_m: f64,
    /// Depression of channels 1..16 below horizontal, degrees (16 values in (0, 90]).
    pub channel_depression_deg: Vec<f64>,
    /// Farthest reported range, metres; farther returns are no-echo.
    pub max_range_m: f64,
    /// Range noise standard deviation at 0 m, metres.
    pub range_noise_m: f64,
    /// Range noise growth, metres of standard deviation per metre of range.
    pub range_noise_per_m: f64,
    /// Probability that a channel drops out (no echo) regardless of signal.
    pub dropout_probability: f64,
    /// Probability of a spurious return per channel (dust, insects); leaves and rain add more.
    pub spurious_probability: f64,
    /// Amplitude below which the echo is lost (sensor units).
    pub amplitude_threshold: f64,
}

impl Default for LeddarConfig {
    fn default() -> Self {
        let g = curb_data::LeddarGeometry::default();
        LeddarConfig {
            mount_height_m: g.mount_height_m,
            channel_depression_deg: g.channel_depression_deg,
            max_range_m: g.max_range_m,
            range_noise_m: 0.01,
            range_noise_per_m: 0.004,
            dropout_probability: 0.01,
            spurious_probability: 0.003,
            amplitude_threshold: 2.0,
        }
    }
}

impl LeddarConfig {
    /// The geometry written to `dataset.toml`.
    pub fn geometry(&self) -> curb_data::LeddarGeometry {
        curb_data::LeddarGeometry {
            mount_height_m: self.mount_height_m,
            channel_depression_deg: self.channel_depression_deg.clone(),
            max_range_m: self.max_range_m,
        }
    }
}

/// `[variety]`: domain variety. When `enabled`, every walk (session) draws, uniformly within
/// these ranges, what one camera and one Leddar unit would fix for a whole recording; the
/// scene layouts are the same as with the switch off. Off, the simulator makes exactly what it
/// makes without this table. The Leddar mounting drawn per walk is written to `dataset.toml`
/// (`[[leddar_sessions]]`).
///
/// | Key | Default range | Physical source |
/// |-----|---------------|-----------------|
/// | `exposure` | 0.6–1.6 (×) | auto-exposure of a CMOS camera settles within about ±0.7 EV of mid-grey on scenes with sky, shadow and bright pavement |
/// | `camera_noise` | 0.005–0.04 | temporal noise std of an 8-bit CMOS output, fraction of full scale: ≈ 46 dB SNR at base gain to ≈ 28 dB at high analogue gain (replaces `camera.noise`) |
/// | `gamma` | 0.8–1.25 | the output transfer curve relative to the simulator's (sRGB / Rec. 709 encoding and in-camera tone curves, ≈ 1/2.6 … 1/1.8) |
/// | `blur_probability` | 0.05–0.5 | share of frames with motion blur: exposure times of 2–20 ms at walking speed with head bounce |
/// | `max_blur_px` | 2–12 | the same exposure range in pixels of vertical smear |
/// | `hfov_deg` | 55–100 | M12 board lenses on 1/3"–1/2.7" sensors (2.1–4 mm focal length) |
/// | `camera_height_m` | 0.8–1.2 | handle-bar mounts of walkers and rollators |
/// | `camera_pitch_deg` | 25–45 | a mount aimed at the 1–3 m zone from those heights |
/// | `vignetting` | 0.1–0.6 | weight k of the lens's cos³ light fall-off, v = 1 − k(1 − cos³θ): short M12 lenses lose 20–60 % of the light at the corner; the fixed model uses k = 0.4 |
/// | `leddar_height_m` | 0.6–1.2 | where a 70 × 50 mm Leddar M16 module fits on a walker frame |
/// | `leddar_pitch_deg` | −4–4 | mounting tilt added to every channel's depression (bracket tolerance, user adjustment) |
/// | `range_offset_m` | −0.05–0.05 | a unit's constant range bias: the M16 datasheet accuracy of ±5 cm |
/// | `range_noise_m` | 0.005–0.02 | range noise std at 0 m of a good echo (replaces `leddar.range_noise_m`; M16 readings repeat to ≈ 1 cm on bright targets) |
/// | `range_noise_per_m` | 0.002–0.008 | growth of that std per metre of range (replaces `leddar.range_noise_per_m`): the echo weakens as 1/r² |
/// | `weak_amplitude` | 2–20 | amplitude below which the noise grows further, as √(weak / amplitude): timing jitter of a time-of-flight echo scales with 1/√SNR (the detection threshold is `leddar.amplitude_threshold`) |
/// | `dropout_probability` | 0.002–0.05 | lost echoes per channel and frame (replaces `leddar.dropout_probability`) |
/// | `spurious_probability` | 0.001–0.02 | spurious echoes per channel and frame (dust, insects, cross-talk; replaces `leddar.spurious_probability`; leaves and rain add as before) |
/// | `wet_reflectivity` | 0.3–0.8 | NIR reflectivity of wet ground relative to dry (a water film darkens asphalt and concrete by 20–70 % at 905 nm; the fixed value is 0.5) |
/// | `litter_fraction` | 0–0.15 | share of the pavement covered by vegetation and litter (grass in joints, twigs, paper, bottles) |
/// | `litter_height_m` | 0.01–0.08 | height of that cover: a beam meeting it echoes from its top, above the pavement |
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VarietyConfig {
    /// Draw the settings below per walk (CLI `--variety`).
    pub enabled: bool,
    /// Exposure: scale of the scene luminance, [min, max].
    pub exposure: [f64; 2],
    /// Sensor noise std, fraction of full scale, [min, max].
    pub camera_noise: [f64; 2],
    /// Output gamma (pixel = luminance^(1/gamma)), [min, max].
    pub gamma: [f64; 2],
    /// Share of frames with motion blur, [min, max].
    pub blur_probability: [f64; 2],
    /// Largest motion blur, pixels, [min, max].
    pub max_blur_px: [u32; 2],
    /// Horizontal field of view, degrees, [min, max].
    pub hfov_deg: [f64; 2],
    /// Camera optical centre above the pavement, metres, [min, max].
    pub camera_height_m: [f64; 2],
    /// Camera pitch below horizontal, degrees, [min, max].
    pub camera_pitch_deg: [f64; 2],
    /// Vignetting: weight of the cos³ light fall-off, [min, max].
    pub vignetting: [f64; 2],
    /// Leddar mount height, metres, [min, max].
    pub leddar_height_m: [f64; 2],
    /// Leddar mounting tilt added to every channel's depression, degrees, [min, max].
    pub leddar_pitch_deg: [f64; 2],
    /// Constant range bias of the unit, metres, [min, max].
    pub range_offset_m: [f64; 2],
    /// Range noise std at 0 m, metres, [min, max].
    pub range_noise_m: [f64; 2],
    /// Range noise growth per metre of range, [min, max].
    pub range_noise_per_m: [f64; 2],
    /// Amplitude below which range noise grows as sqrt(weak / amplitude), sensor units, [min, max].
    pub weak_amplitude: [f64; 2],
    /// Lost echoes per channel and frame, [min, max].
    pub dropout_probability: [f64; 2],
    /// Spurious echoes per channel and frame, [min, max].
    pub spurious_probability: [f64; 2],
    /// NIR reflectivity of wet ground relative to dry, [min, max].
    pub wet_reflectivity: [f64; 2],
    /// Share of the pavement covered by vegetation and litter, [min, max].
    pub litter_fraction: [f64; 2],
    /// Height of that cover, metres, [min, max].
    pub litter_height_m: [f64; 2],
}

impl Default for VarietyConfig {
    fn default() -> Self {
        VarietyConfig {
            enabled: false,
            exposure: [0.6, 1.6],
            camera_noise: [0.005, 0.04],
            gamma: [0.8, 1.25],
            blur_probability: [0.05, 0.5],
            max_blur_px: [2, 12],
            hfov_deg: [55.0, 100.0],
            camera_height_m: [0.8, 1.2],
            camera_pitch_deg: [25.0, 45.0],
            vignetting: [0.1, 0.6],
            leddar_height_m: [0.6, 1.2],
            leddar_pitch_deg: [-4.0, 4.0],
            range_offset_m: [-0.05, 0.05],
            range_noise_m: [0.005, 0.02],
            range_noise_per_m: [0.002, 0.008],
            weak_amplitude: [2.0, 20.0],
            dropout_probability: [0.002, 0.05],
            spurious_probability: [0.001, 0.02],
            wet_reflectivity: [0.3, 0.8],
            litter_fraction: [0.0, 0.15],
            litter_height_m: [0.01, 0.08],
        }
    }
}

impl VarietyConfig {
    /// True for the default table (switch off, default ranges): then it is not written out.
    pub fn is_default(&self) -> bool {
        *self == VarietyConfig::default()
    }

    fn check(&self) -> Result<()> {
        real_interval("variety.exposure", self.exposure, 0.05, 20.0)?;
        real_interval("variety.camera_noise", self.camera_noise, 0.0, 0.5)?;
        real_interval("variety.gamma", self.gamma, 0.2, 5.0)?;
        real_interval("variety.blur_probability", self.blur_probability, 0.0, 1.0)?;
        int_interval("variety.max_blur_px", self.max_blur_px, 0, 64)?;
        real_interval("variety.hfov_deg", self.hfov_deg, 10.0, 150.0)?;
        real_interval("variety.camera_height_m", self.camera_height_m, 0.2, 3.0)?;
        real_interval("variety.camera_pitch_deg", self.camera_pitch_deg, 0.0, 80.0)?;
        real_interval("variety.vignetting", self.vignetting, 0.0, 0.95)?;
        real_interval("variety.leddar_height_m", self.leddar_height_m, 0.1, 3.0)?;
        real_interval(
            "variety.leddar_pitch_deg",
            self.leddar_pitch_deg,
            -30.0,
            30.0,
        )?;
        real_interval("variety.range_offset_m", self.range_offset_m, -0.5, 0.5)?;
        real_interval("variety.range_noise_m", self.range_noise_m, 0.0, 1.0)?;
        real_interval(
            "variety.range_noise_per_m",
            self.range_noise_per_m,
            0.0,
            0.2,
        )?;
        real_interval("variety.weak_amplitude", self.weak_amplitude, 0.0, 1.0e4)?;
        real_interval(
            "variety.dropout_probability",
            self.dropout_probability,
            0.0,
            1.0,
        )?;
        real_interval(
            "variety.spurious_probability",
            self.spurious_probability,
            0.0,
            1.0,
        )?;
        real_interval("variety.wet_reflectivity", self.wet_reflectivity, 0.0, 1.0)?;
        real_interval("variety.litter_fraction", self.litter_fraction, 0.0, 1.0)?;
        real_interval("variety.litter_height_m", self.litter_height_m, 0.0, 0.3)?;
        Ok(())
    }
}

/// `[scene]`: what the walks contain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Distance of a positive curb ahead along the walking direction, metres [min, max].
    pub positive_distance_m: [f64; 2],
    /// Largest approach angle of a positive (walking direction vs curb normal), degrees.
    pub approach_max_deg: f64,
    /// Curb height range, metres [min, max].
    pub curb_height_m: [f64; 2],
    /// Share of curbs that are lowered kerbs (height 0.02–0.05 m).
    pub lowered_kerb_fraction: f64,
    /// Walking speed range, metres per second [min, max].
    pub walk_speed_mps: [f64; 2],
    /// Vertical bounce of the sensor head, metres (uniform ±).
    pub height_jitter_m: f64,
    /// Pitch jitter of the walker, degrees (uniform ±).
    pub pitch_jitter_deg: f64,
    /// Roll jitter of the walker, degrees (uniform ±).
    pub roll_jitter_deg: f64,
    /// Heading wobble per frame, degrees (uniform ±).
    pub yaw_jitter_deg: f64,
    /// Relative weights of the negative scenes: curb to the side, open pavement, wall ahead,
    /// step-down ahead, driveway ahead, curb far ahead (beyond the positive range).
    pub negative_weights: NegativeWeights,
    /// Share of walks at dusk.
    pub dusk_fraction: f64,
    /// Share of walks at night.
    pub night_fraction: f64,
    /// Share of wet walks.
    pub wet_fraction: f64,
    /// Share of walks with leaves on the ground.
    pub leaves_fraction: f64,
    /// Share of walks on mosaic cobbles instead of slabs.
    pub cobble_fraction: f64,
    /// Share of scene segments with an obstacle (car, pole, pedestrian); poles and pedestrians
    /// stand clear of the walker's path (`scene::in_walkers_way`), so a few segments end up with
    /// none.
    pub obstacle_fraction: f64,
    /// Share of daylight segments with a cast shadow.
    pub shadow_fraction: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            positive_distance_m: [1.0, 3.0],
            approach_max_deg: 40.0,
            curb_height_m: [0.02, 0.20],
            lowered_kerb_fraction: 0.15,
            walk_speed_mps: [0.6, 1.2],
            height_jitter_m: 0.02,
            pitch_jitter_deg: 2.0,
            roll_jitter_deg: 2.0,
            yaw_jitter_deg: 2.0,
            negative_weights: NegativeWeights::default(),
            dusk_fraction: 0.2,
            night_fraction: 0.15,
            wet_fraction: 0.25,
            leaves_fraction: 0.2,
            cobble_fraction: 0.4,
            obstacle_fraction: 0.3,
            shadow_fraction: 0.4,
        }
    }
}

/// `[scene.negative_weights]`: relative frequency of each negative scene (need not sum to 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NegativeWeights {
    /// Walking along the pavement, curb to the side (approach angle ≥ 60°).
    pub side: f64,
    /// Open pavement, no curb.
    pub open: f64,
    /// A wall ahead.
    pub wall: f64,
    /// A step down to more pavement ahead.
    pub stepdown: f64,
    /// A driveway (concrete band, no drop) ahead.
    pub driveway: f64,
    /// A curb ahead but beyond the positive range (+1 m margin).
    pub far: f64,
}

impl Default for NegativeWeights {
    fn default() -> Self {
        NegativeWeights {
            side: 0.35,
            open: 0.15,
            wall: 0.15,
            stepdown: 0.15,
            driveway: 0.1,
            far: 0.1,
        }
    }
}

impl NegativeWeights {
    /// The weights in scene order.
    pub fn as_array(&self) -> [f64; 6] {
        [
            self.side,
            self.open,
            self.wall,
            self.stepdown,
            self.driveway,
            self.far,
        ]
    }
}

/// A range error on the dotted `key`.
fn bad(key: &str, message: String) -> Error {
    ConfigError::new(key, message).into()
}

impl SimConfig {
    /// Read a TOML file: unknown keys, wrong types and values out of range are errors naming the
    /// file, the line and the dotted key.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).at(path)?;
        let origin = path.display().to_string();
        let src = Source::new(&origin, &text);
        let cfg: SimConfig = src.parse()?;
        cfg.check().map_err(|e| match e {
            Error::Config(e) => Error::Config(src.locate(e)),
            other => other,
        })?;
        Ok(cfg)
    }

    /// Parse TOML text (no range check); the error names the line and the key.
    pub fn from_toml_str(text: &str) -> std::result::Result<Self, ConfigError> {
        Source::new("config", text).parse()
    }

    /// Range-check every value before any work; the error names the dotted key.
    pub fn check(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            return Err(bad("name", "must not be empty".into()));
        }
        int("frames_per_session", self.frames_per_session, 1, 100_000)?;
        int("frame_interval_ms", self.frame_interval_ms, 1, 10_000)?;
        int("leddar_jitter_ms", self.leddar_jitter_ms, 0, 40)?;
        if self.leddar_jitter_ms * 2 >= self.frame_interval_ms {
            return Err(bad(
                "leddar_jitter_ms",
                format!(
                    "{} must be below half of frame_interval_ms ({})",
                    self.leddar_jitter_ms, self.frame_interval_ms
                ),
            ));
        }
        real("positive_fraction", self.positive_fraction, 0.05, 0.95)?;
        int("chunk_frames", self.chunk_frames, 1, 65_536)?;

        let cam = &self.camera;
        int("camera.width", cam.width, 16, 4096)?;
        int("camera.height", cam.height, 16, 4096)?;
        real("camera.height_m", cam.height_m, 0.2, 3.0)?;
        real("camera.pitch_deg", cam.pitch_deg, 0.0, 80.0)?;
        real("camera.hfov_deg", cam.hfov_deg, 10.0, 150.0)?;
        real("camera.noise", cam.noise, 0.0, 0.5)?;
        real("camera.blur_probability", cam.blur_probability, 0.0, 1.0)?;
        int("camera.max_blur_px", cam.max_blur_px, 0, 64)?;

        let l = &self.leddar;
        real("leddar.mount_height_m", l.mount_height_m, 0.1, 3.0)?;
        if l.channel_depression_deg.len() != curb_data::N_CHANNELS {
            return Err(bad(
                "leddar.channel_depression_deg",
                format!(
                    "needs exactly {} values, got {}",
                    curb_data::N_CHANNELS,
                    l.channel_depression_deg.len()
                ),
            ));
        }
        for &a in &l.channel_depression_deg {
            if !(a.is_finite() && a > 0.5 && a <= 90.0) {
                return Err(bad(
                    "leddar.channel_depression_deg",
                    format!("{a} is outside (0.5, 90]"),
                ));
            }
        }
        real("leddar.max_range_m", l.max_range_m, 1.0, 500.0)?;
        real("leddar.range_noise_m", l.range_noise_m, 0.0, 1.0)?;
        real("leddar.range_noise_per_m", l.range_noise_per_m, 0.0, 0.2)?;
        real(
            "leddar.dropout_probability",
            l.dropout_probability,
            0.0,
            1.0,
        )?;
        real(
            "leddar.spurious_probability",
            l.spurious_probability,
            0.0,
            1.0,
        )?;
        real(
            "leddar.amplitude_threshold",
            l.amplitude_threshold,
            0.0,
            1.0e4,
        )?;

        let s = &self.scene;
        real_interval(
            "scene.positive_distance_m",
            s.positive_distance_m,
            0.3,
            20.0,
        )?;
        real("scene.approach_max_deg", s.approach_max_deg, 0.0, 55.0)?;
        real_interval("scene.curb_height_m", s.curb_height_m, 0.0, 0.5)?;
        real(
            "scene.lowered_kerb_fraction",
            s.lowered_kerb_fraction,
            0.0,
            1.0,
        )?;
        real_interval("scene.walk_speed_mps", s.walk_speed_mps, 0.05, 3.0)?;
        real("scene.height_jitter_m", s.height_jitter_m, 0.0, 0.2)?;
        real("scene.pitch_jitter_deg", s.pitch_jitter_deg, 0.0, 15.0)?;
        real("scene.roll_jitter_deg", s.roll_jitter_deg, 0.0, 15.0)?;
        real("scene.yaw_jitter_deg", s.yaw_jitter_deg, 0.0, 15.0)?;
        let w = s.negative_weights.as_array();
        let names = ["side", "open", "wall", "stepdown", "driveway", "far"];
        for (v, n) in w.iter().zip(names) {
            real(&format!("scene.negative_weights.{n}"), *v, 0.0, 1.0e6)?;
        }
        if w.iter().sum::<f64>() <= 0.0 {
            return Err(bad("scene.negative_weights", "all weights are zero".into()));
        }
        real("scene.dusk_fraction", s.dusk_fraction, 0.0, 1.0)?;
        real("scene.night_fraction", s.night_fraction, 0.0, 1.0)?;
        if s.dusk_fraction + s.night_fraction > 1.0 {
            return Err(bad(
                "scene.night_fraction",
                "dusk_fraction + night_fraction exceeds 1".into(),
            ));
        }
        real("scene.wet_fraction", s.wet_fraction, 0.0, 1.0)?;
        real("scene.leaves_fraction", s.leaves_fraction, 0.0, 1.0)?;
        real("scene.cobble_fraction", s.cobble_fraction, 0.0, 1.0)?;
        real("scene.obstacle_fraction", s.obstacle_fraction, 0.0, 1.0)?;
        real("scene.shadow_fraction", s.shadow_fraction, 0.0, 1.0)?;
        self.variety.check()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() -> Result<()> {
        let cfg = SimConfig::default();
        cfg.check()?;
        let text = toml::to_string(&cfg).expect("serialize");
        let back = SimConfig::from_toml_str(&text)?;
        assert_eq!(back, cfg);
        Ok(())
    }

    #[test]
    fn example_config_is_the_default() -> Result<()> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/sim.toml");
        assert_eq!(SimConfig::load(&path)?, SimConfig::default());
        // The other walker of the README's transfer figures loads too.
        let other = SimConfig::load(&path.with_file_name("sim-other.toml"))?;
        assert_ne!(other, SimConfig::default());
        assert_eq!(other.leddar.mount_height_m, 0.8);
        assert_eq!(other.frame_interval_ms, 500);
        Ok(())
    }

    #[test]
    fn variety_is_written_only_when_set() -> Result<()> {
        let off = toml::to_string(&SimConfig::default()).expect("serialize");
        assert!(!off.contains("variety"), "{off}");
        let mut cfg = SimConfig::default();
        cfg.variety.enabled = true;
        cfg.variety.hfov_deg = [60.0, 60.0];
        let text = toml::to_string(&cfg).expect("serialize");
        let back = SimConfig::from_toml_str(&text)?;
        assert_eq!(back, cfg);
        let bad = SimConfig::from_toml_str("[variety]\nenabled = true\nhfov_deg = [90.0, 60.0]\n")?;
        let e = bad.check().expect_err("min above max accepted").to_string();
        assert!(e.contains("variety.hfov_deg"), "{e}");
        Ok(())
    }

    #[test]
    fn unknown_key_is_named() {
        let e =
            SimConfig::from_toml_str("[camera]\nwidht = 10\n").expect_err("unknown key accepted");
        assert_eq!((e.line(), e.key()), (2, "camera.widht"), "{e}");
    }

    #[test]
    fn out_of_range_names_key() {
        let cfg = SimConfig::from_toml_str("[camera]\nwidth = 3\n").unwrap();
        let e = cfg.check().expect_err("width 3 accepted").to_string();
        assert!(e.contains("camera.width"), "{e}");
        let cfg = SimConfig::from_toml_str("[leddar]\nchannel_depression_deg = [45.0]\n").unwrap();
        assert!(cfg.check().is_err());
    }

    #[test]
    fn a_files_range_error_names_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.toml");
        std::fs::write(
            &path,
            "name = \"w\"\n\n[scene]\nwet_fraction = 0.2\nnight_fraction = 1.5\n",
        )
        .unwrap();
        let e = SimConfig::load(&path)
            .expect_err("night 1.5 accepted")
            .to_string();
        let want = format!(
            "{}:5: key `scene.night_fraction`: 1.5 is outside [0, 1]",
            path.display()
        );
        assert_eq!(e, want);
    }
}
