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
use std::path::Path;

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

/// Collects range errors with the origin of the configuration.
struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn err(&self, key: &str, message: String) -> Error {
        Error::Config {
            origin: self.origin.to_string(),
            key: key.to_string(),
            message,
        }
    }

    fn range(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.err(key, format!("{v} is outside [{lo}, {hi}]")))
        }
    }

    fn range_u(&self, key: &str, v: u32, lo: u32, hi: u32) -> Result<()> {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(self.err(key, format!("{v} is outside [{lo}, {hi}]")))
        }
    }

    fn interval(&self, key: &str, v: [f64; 2], lo: f64, hi: f64) -> Result<()> {
        self.range(key, v[0], lo, hi)?;
        self.range(key, v[1], lo, hi)?;
        if v[0] > v[1] {
            return Err(self.err(key, format!("min {} is above max {}", v[0], v[1])));
        }
        Ok(())
    }
}

impl SimConfig {
    /// Read a TOML file: unknown keys and wrong types are errors naming the key and line; the
    /// result is range-checked with [`SimConfig::check`].
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let cfg = Self::from_toml_str(&text).map_err(|message| Error::ConfigParse {
            path: path.to_path_buf(),
            message,
        })?;
        cfg.check_with_origin(&path.display().to_string())?;
        Ok(cfg)
    }

    /// Parse TOML text (no range check); the error text names the key and line.
    pub fn from_toml_str(text: &str) -> std::result::Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string().trim_end().to_string())
    }

    /// Range-check every value before any work; the error names the dotted key.
    pub fn check(&self) -> Result<()> {
        self.check_with_origin("config")
    }

    fn check_with_origin(&self, origin: &str) -> Result<()> {
        let c = Checker { origin };
        if self.name.trim().is_empty() {
            return Err(c.err("name", "must not be empty".into()));
        }
        c.range_u("frames_per_session", self.frames_per_session, 1, 100_000)?;
        c.range_u("frame_interval_ms", self.frame_interval_ms, 1, 10_000)?;
        c.range_u("leddar_jitter_ms", self.leddar_jitter_ms, 0, 40)?;
        if self.leddar_jitter_ms * 2 >= self.frame_interval_ms {
            return Err(c.err(
                "leddar_jitter_ms",
                format!(
                    "{} must be below half of frame_interval_ms ({})",
                    self.leddar_jitter_ms, self.frame_interval_ms
                ),
            ));
        }
        c.range("positive_fraction", self.positive_fraction, 0.05, 0.95)?;
        c.range_u("chunk_frames", self.chunk_frames, 1, 65_536)?;

        let cam = &self.camera;
        c.range_u("camera.width", cam.width, 16, 4096)?;
        c.range_u("camera.height", cam.height, 16, 4096)?;
        c.range("camera.height_m", cam.height_m, 0.2, 3.0)?;
        c.range("camera.pitch_deg", cam.pitch_deg, 0.0, 80.0)?;
        c.range("camera.hfov_deg", cam.hfov_deg, 10.0, 150.0)?;
        c.range("camera.noise", cam.noise, 0.0, 0.5)?;
        c.range("camera.blur_probability", cam.blur_probability, 0.0, 1.0)?;
        c.range_u("camera.max_blur_px", cam.max_blur_px, 0, 64)?;

        let l = &self.leddar;
        c.range("leddar.mount_height_m", l.mount_height_m, 0.1, 3.0)?;
        if l.channel_depression_deg.len() != curb_data::N_CHANNELS {
            return Err(c.err(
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
                return Err(c.err(
                    "leddar.channel_depression_deg",
                    format!("{a} is outside (0.5, 90]"),
                ));
            }
        }
        c.range("leddar.max_range_m", l.max_range_m, 1.0, 500.0)?;
        c.range("leddar.range_noise_m", l.range_noise_m, 0.0, 1.0)?;
        c.range("leddar.range_noise_per_m", l.range_noise_per_m, 0.0, 0.2)?;
        c.range(
            "leddar.dropout_probability",
            l.dropout_probability,
            0.0,
            1.0,
        )?;
        c.range(
            "leddar.spurious_probability",
            l.spurious_probability,
            0.0,
            1.0,
        )?;
        c.range(
            "leddar.amplitude_threshold",
            l.amplitude_threshold,
            0.0,
            1.0e4,
        )?;

        let s = &self.scene;
        c.interval(
            "scene.positive_distance_m",
            s.positive_distance_m,
            0.3,
            20.0,
        )?;
        c.range("scene.approach_max_deg", s.approach_max_deg, 0.0, 55.0)?;
        c.interval("scene.curb_height_m", s.curb_height_m, 0.0, 0.5)?;
        c.range(
            "scene.lowered_kerb_fraction",
            s.lowered_kerb_fraction,
            0.0,
            1.0,
        )?;
        c.interval("scene.walk_speed_mps", s.walk_speed_mps, 0.05, 3.0)?;
        c.range("scene.height_jitter_m", s.height_jitter_m, 0.0, 0.2)?;
        c.range("scene.pitch_jitter_deg", s.pitch_jitter_deg, 0.0, 15.0)?;
        c.range("scene.roll_jitter_deg", s.roll_jitter_deg, 0.0, 15.0)?;
        c.range("scene.yaw_jitter_deg", s.yaw_jitter_deg, 0.0, 15.0)?;
        let w = s.negative_weights.as_array();
        let names = ["side", "open", "wall", "stepdown", "driveway", "far"];
        for (v, n) in w.iter().zip(names) {
            c.range(&format!("scene.negative_weights.{n}"), *v, 0.0, 1.0e6)?;
        }
        if w.iter().sum::<f64>() <= 0.0 {
            return Err(c.err("scene.negative_weights", "all weights are zero".into()));
        }
        c.range("scene.dusk_fraction", s.dusk_fraction, 0.0, 1.0)?;
        c.range("scene.night_fraction", s.night_fraction, 0.0, 1.0)?;
        if s.dusk_fraction + s.night_fraction > 1.0 {
            return Err(c.err(
                "scene.night_fraction",
                "dusk_fraction + night_fraction exceeds 1".into(),
            ));
        }
        c.range("scene.wet_fraction", s.wet_fraction, 0.0, 1.0)?;
        c.range("scene.leaves_fraction", s.leaves_fraction, 0.0, 1.0)?;
        c.range("scene.cobble_fraction", s.cobble_fraction, 0.0, 1.0)?;
        c.range("scene.obstacle_fraction", s.obstacle_fraction, 0.0, 1.0)?;
        c.range("scene.shadow_fraction", s.shadow_fraction, 0.0, 1.0)?;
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
        let back = SimConfig::from_toml_str(&text).map_err(|m| Error::ConfigParse {
            path: "inline".into(),
            message: m,
        })?;
        assert_eq!(back, cfg);
        Ok(())
    }

    #[test]
    fn example_config_is_the_default() -> Result<()> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/sim.toml");
        assert_eq!(SimConfig::load(&path)?, SimConfig::default());
        Ok(())
    }

    #[test]
    fn unknown_key_is_named() {
        let e =
            SimConfig::from_toml_str("[camera]\nwidht = 10\n").expect_err("unknown key accepted");
        assert!(e.contains("widht"), "{e}");
    }

    #[test]
    fn out_of_range_names_key() {
        let cfg = SimConfig::from_toml_str("[camera]\nwidth = 3\n").unwrap();
        let e = cfg.check().expect_err("width 3 accepted").to_string();
        assert!(e.contains("camera.width"), "{e}");
        let cfg = SimConfig::from_toml_str("[leddar]\nchannel_depression_deg = [45.0]\n").unwrap();
        assert!(cfg.check().is_err());
    }
}
