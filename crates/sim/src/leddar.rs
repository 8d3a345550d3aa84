//! Leddar M16 physics: 16 beams fanned vertically in the walking direction, ray hits, range
//! noise, amplitudes, dropouts and spurious returns.
use curb_data::{LeddarDistances, N_CHANNELS};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::camera::{ffloor, noise};
use crate::config::LeddarConfig;
use crate::scene::{Light, Scene, Surface};
use crate::trace::trace;
use crate::variety::LeddarUnit;

/// NIR reflectivity of vegetation and litter (green leaves and paper are bright at 905 nm).
const LITTER_REFLECTIVITY: [f32; 2] = [0.4, 0.8];
/// Size of a litter patch on the pavement, metres.
const LITTER_CELL_M: f32 = 0.06;

/// Amplitude of a perfectly white Lambertian target 1 m away, seen head-on (sensor units).
const AMPLITUDE_SCALE: f32 = 400.0;

/// One Leddar frame as the sensor reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct LeddarReading {
    /// Distances of channels 1..16, metres; `None` = no echo.
    pub distances: LeddarDistances,
    /// Amplitudes of channels 1..16 (sensor units; 0 for no echo).
    pub amplitudes: [f32; N_CHANNELS],
}

/// Per-channel ground truth of one Leddar frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LeddarTruth {
    /// Noise-free range of the geometric hit, metres (the beam's first surface).
    pub true_range_m: [f32; N_CHANNELS],
    /// Surface the beam hit.
    pub surface: [Surface; N_CHANNELS],
    /// The reported echo is a spurious return (leaf, rain drop, dust) at a random nearer range.
    pub spurious: [bool; N_CHANNELS],
    /// The channel reports no echo.
    pub no_echo: [bool; N_CHANNELS],
    /// The echo came from vegetation or litter lying on the pavement (above the ground).
    pub litter: [bool; N_CHANNELS],
    /// Height of the sensor above the walker's pavement this frame, metres.
    pub sensor_height_m: f32,
    /// Effective depression of each beam this frame (configured + walker pitch), degrees.
    pub depression_deg: [f32; N_CHANNELS],
}

/// Near-infrared reflectivity of a surface (dry), roughly its albedo.
fn reflectivity(s: &Scene, surface: Surface, albedo_obstacle: f32) -> f32 {
    let c = &s.cond;
    let dry = match surface {
        Surface::Pavement | Surface::LowerPavement => c.pavement_albedo,
        Surface::CurbTop => c.curb_albedo,
        Surface::Road => c.road_albedo,
        Surface::Marking => 0.8,
        Surface::Concrete => 0.6,
        Surface::Wall => s.wall.map_or(0.5, |w| w.albedo),
        Surface::Car | Surface::Pole | Surface::Pedestrian => albedo_obstacle,
        Surface::Sky => 0.0,
    };
    let wet = c.wet && surface.is_ground();
    // Leaves raise the mean reflectivity a little (dry leaves are bright in NIR).
    let leaf = if surface.is_ground() {
        1.0 + 0.3 * c.leaves
    } else {
        1.0
    };
    dry * leaf * if wet { s.wet_reflectivity } else { 1.0 }
}

/// Height of the vegetation or litter cover at ground point `p` (walker frame), metres, and its
/// reflectivity; `None` where the pavement is bare. Patches are anchored to the world (the
/// scene's texture frame), so a patch stays put as the walker passes it.
pub fn litter_at(s: &Scene, p: [f32; 3]) -> Option<(f32, f32)> {
    let l = &s.litter;
    if l.fraction <= 0.0 || l.height_m <= 0.0 {
        return None;
    }
    let tex_t = [-s.tex_n[1], s.tex_n[0]];
    let u = s.tex_n[0] * p[0] + s.tex_n[1] * p[1] + s.tex_u;
    let v = tex_t[0] * p[0] + tex_t[1] * p[1] + s.tex_v;
    let (i, j) = (ffloor(u / LITTER_CELL_M), ffloor(v / LITTER_CELL_M));
    let seed = s.cond.tex_seed;
    if noise(i, j, seed ^ 0x717e) >= l.fraction {
        return None;
    }
    let h = l.height_m * (0.3 + 0.7 * noise(i, j, seed ^ 0x0b0b));
    let [r0, r1] = LITTER_REFLECTIVITY;
    Some((h, r0 + (r1 - r0) * noise(i, j, seed ^ 0x5ca1)))
}

/// Simulate the 16 channels for a scene. The sensor sits at `mount_height_m + bounce` above the
/// pavement at the walker origin; channel i points `depression[i] + pitch` below horizontal in the
/// x–z plane, rotated about x by the walker's roll.
pub fn simulate_leddar(
    cfg: &LeddarConfig,
    s: &Scene,
    rng: &mut ChaCha8Rng,
) -> (LeddarReading, LeddarTruth) {
    simulate_leddar_unit(cfg, None, s, rng)
}

/// [`simulate_leddar`] for one drawn Leddar unit (domain variety): its range bias, its
/// range noise growing at weak amplitudes, and echoes off the scene's vegetation and litter.
/// `unit = None` is the fixed model.
pub fn simulate_leddar_unit(
    cfg: &LeddarConfig,
    unit: Option<&LeddarUnit>,
    s: &Scene,
    rng: &mut ChaCha8Rng,
) -> (LeddarReading, LeddarTruth) {
    let h = cfg.mount_height_m as f32 + s.bounce_m;
    let o = [0.0, 0.0, h];
    let (sr, cr) = s.roll_deg.to_radians().sin_cos();
    let mut distances: LeddarDistances = [None; N_CHANNELS];
    let mut amplitudes = [0.0f32; N_CHANNELS];
    let mut truth = LeddarTruth {
        true_range_m: [0.0; N_CHANNELS],
        surface: [Surface::Sky; N_CHANNELS],
        spurious: [false; N_CHANNELS],
        no_echo: [false; N_CHANNELS],
        litter: [false; N_CHANNELS],
        sensor_height_m: h,
        depression_deg: [0.0; N_CHANNELS],
    };
    let mut p_spur = cfg.spurious_probability as f32;
    if s.cond.leaves > 0.0 {
        p_spur += 0.01 + 0.03 * s.cond.leaves;
    }
    if s.cond.wet {
        p_spur += 0.01;
    }
    // Sunlight raises the noise floor of a time-of-flight sensor.
    let sun = if s.cond.light == Light::Day { 1.3 } else { 1.0 };
    let max_range = cfg.max_range_m as f32;
    for i in 0..N_CHANNELS {
        let dep = cfg.channel_depression_deg.get(i).copied().unwrap_or(45.0) as f32 + s.pitch_deg;
        truth.depression_deg[i] = dep;
        let (sa, ca) = dep.to_radians().sin_cos();
        let r = [ca, sa * sr, -sa * cr];
        let mut hit = trace(s, o, r);
        let mut litter_refl = None;
        if unit.is_some()
            && matches!(hit.surface, Surface::Pavement | Surface::CurbTop)
            && let Some((lh, lr)) = litter_at(s, hit.p)
        {
            // The beam meets the top of the cover before the pavement.
            hit.t = (hit.t - lh / (-r[2]).max(1e-3)).max(0.05);
            hit.p[2] += lh;
            litter_refl = Some(lr);
            truth.litter[i] = true;
        }
        truth.true_range_m[i] = hit.t;
        truth.surface[i] = hit.surface;
        // Draw every random number in a fixed order so one channel's outcome never shifts another's.
        let u_spur: f32 = rng.random();
        let u_drop: f32 = rng.random();
        let u_range: f32 = rng.random();
        let n_range: f32 = rng.sample(StandardNormal);
        let n_amp: f32 = rng.sample(StandardNormal);
        if u_spur < p_spur {
            truth.spurious[i] = true;
            let d = 0.1 + u_range * (hit.t.min(max_range) - 0.1).max(0.05);
            distances[i] = Some(d);
            amplitudes[i] = (4.0 + 12.0 * u_drop).max(0.5);
            continue;
        }
        let albedo = s
            .obstacles
            .get(hit.obstacle as usize)
            .map_or(0.5, |o| o.albedo);
        let refl = litter_refl.unwrap_or_else(|| reflectivity(s, hit.surface, albedo));
        let amp = AMPLITUDE_SCALE * refl * hit.cos_inc.max(0.02) / (hit.t * hit.t).max(0.01)
            * (1.0 + 0.08 * n_amp).max(0.2);
        let mut p_drop = cfg.dropout_probability as f32;
        if s.cond.wet && hit.surface.is_ground() {
            // Puddles reflect the beam away.
            p_drop += 0.03;
        }
        let lost = hit.surface == Surface::Sky
            || hit.t > max_range
            || (amp as f64) < cfg.amplitude_threshold
            || u_drop < p_drop;
        if lost {
            truth.no_echo[i] = true;
            continue;
        }
        let mut sigma = (cfg.range_noise_m as f32 + cfg.range_noise_per_m as f32 * hit.t) * sun;
        let mut offset = 0.0;
        if let Some(u) = unit {
            // Timing jitter of a weak echo grows as 1/sqrt(SNR).
            sigma *= (u.weak_amplitude / amp.max(1e-3)).sqrt().max(1.0);
            offset = u.range_offset_m;
        }
        distances[i] = Some((hit.t + offset + sigma * n_range).max(0.01));
        amplitudes[i] = amp;
    }
    (
        LeddarReading {
            distances,
            amplitudes,
        },
        truth,
    )
}
