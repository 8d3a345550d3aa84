//! Domain variety: what one camera and one Leddar unit fix for a whole recording, drawn per walk
//! (session) from the ranges of [`VarietyConfig`] when `[variety] enabled = true`.
//!
//! The draws come from their own ChaCha stream keyed by (seed, session), so the walks' layouts
//! and every frame's scene are the same as with the switch off; only the sensors differ.
use curb_data::LeddarGeometry;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{CameraConfig, LeddarConfig, SimConfig, VarietyConfig};

const VARIETY_DOMAIN: u64 = 0x7a21_e7f0_5e55_0003;

/// Tone and lens settings of one camera (applied on top of [`CameraConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraLook {
    /// Scale of the scene luminance (exposure).
    pub exposure: f32,
    /// Output gamma: pixel = (exposure · luminance)^(1/gamma).
    pub gamma: f32,
    /// Weight k of the cos³ light fall-off, v = 1 − k(1 − cos³θ) (the fixed model: 0.4).
    pub vignetting: f32,
}

/// What one Leddar unit adds to [`LeddarConfig`]'s signal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeddarUnit {
    /// Constant range bias, metres.
    pub range_offset_m: f32,
    /// Amplitude below which the range noise grows as sqrt(weak / amplitude), sensor units.
    pub weak_amplitude: f32,
}

/// Vegetation and litter lying on the pavement of a walk.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Litter {
    /// Share of the pavement covered (0 = none).
    pub fraction: f32,
    /// Height of the cover, metres (each patch is 30–100 % of it).
    pub height_m: f32,
}

/// The sensors of one walk.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSetup {
    /// Camera intrinsics and mounting.
    pub camera: CameraConfig,
    /// Camera tone and lens.
    pub look: CameraLook,
    /// Leddar mounting and signal model.
    pub leddar: LeddarConfig,
    /// The Leddar unit's bias and weak-echo noise.
    pub unit: LeddarUnit,
    /// NIR reflectivity of wet ground relative to dry.
    pub wet_reflectivity: f32,
    /// Vegetation and litter on the pavement.
    pub litter: Litter,
}

impl SessionSetup {
    /// The configuration the walk is simulated with (camera and Leddar replaced).
    pub fn config(&self, base: &SimConfig) -> SimConfig {
        SimConfig {
            camera: self.camera.clone(),
            leddar: self.leddar.clone(),
            ..base.clone()
        }
    }
}

fn uni(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// The sensors of walk `session` under `seed`, or `None` when variety is off.
pub fn session_setup(cfg: &SimConfig, seed: u64, session: u64) -> Option<SessionSetup> {
    let v: &VarietyConfig = &cfg.variety;
    if !v.enabled {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ VARIETY_DOMAIN);
    rng.set_stream(session);
    let r = &mut rng;
    // One draw per setting, in a fixed order.
    let look = CameraLook {
        exposure: uni(r, v.exposure) as f32,
        gamma: uni(r, v.gamma) as f32,
        vignetting: uni(r, v.vignetting) as f32,
    };
    let blur_hi = if v.max_blur_px[1] > v.max_blur_px[0] {
        r.random_range(v.max_blur_px[0]..=v.max_blur_px[1])
    } else {
        v.max_blur_px[0]
    };
    let camera = CameraConfig {
        height_m: uni(r, v.camera_height_m),
        pitch_deg: uni(r, v.camera_pitch_deg),
        hfov_deg: uni(r, v.hfov_deg),
        noise: uni(r, v.camera_noise),
        blur_probability: uni(r, v.blur_probability),
        max_blur_px: blur_hi,
        ..cfg.camera.clone()
    };
    let pitch = uni(r, v.leddar_pitch_deg);
    let leddar = LeddarConfig {
        mount_height_m: uni(r, v.leddar_height_m),
        channel_depression_deg: cfg
            .leddar
            .channel_depression_deg
            .iter()
            .map(|a| (a + pitch).clamp(1.0, 90.0))
            .collect(),
        range_noise_m: uni(r, v.range_noise_m),
        range_noise_per_m: uni(r, v.range_noise_per_m),
        dropout_probability: uni(r, v.dropout_probability),
        spurious_probability: uni(r, v.spurious_probability),
        ..cfg.leddar.clone()
    };
    let unit = LeddarUnit {
        range_offset_m: uni(r, v.range_offset_m) as f32,
        weak_amplitude: uni(r, v.weak_amplitude) as f32,
    };
    let wet_reflectivity = uni(r, v.wet_reflectivity) as f32;
    let litter = Litter {
        fraction: uni(r, v.litter_fraction) as f32,
        height_m: uni(r, v.litter_height_m) as f32,
    };
    Some(SessionSetup {
        camera,
        look,
        leddar,
        unit,
        wet_reflectivity,
        litter,
    })
}

/// The Leddar mounting of walk `session` under `seed`: the drawn one with variety on, else the
/// configured one.
pub fn session_geometry(cfg: &SimConfig, seed: u64, session: u64) -> LeddarGeometry {
    session_setup(cfg, seed, session).map_or_else(|| cfg.leddar.geometry(), |s| s.leddar.geometry())
}
