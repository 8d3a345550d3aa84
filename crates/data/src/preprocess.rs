//! The ONE preprocessing implementation. Training (through the frame cache), tract inference and
//! evaluation all call these functions, so the device sees exactly what the model was trained on.
//!
//! Image: decode → RGB8 (alpha dropped, 16-bit scaled to 8-bit by the `image` crate) → gray
//! `round(0.299 R + 0.587 G + 0.114 B)` (ITU-R BT.601 luma) → resize to 225×225 with a
//! triangle (bilinear) filter, aspect ratio not kept → [`GrayFrame`] (`u8`, what the cache
//! stores) → `f32` value `(p / 255 − mean) / std` (defaults mean 0.5, std 0.5, so [−1, 1]).
//! With `per_frame`, `mean` and `std` are the frame's own (over its 225·225 values scaled to
//! [0, 1], the std at least 1/255), so the input is the same under any exposure or gain.
//!
//! Leddar, as ranges (without `ground`): each channel distance `d` in metres, no echo →
//! `no_echo_fill_m`; then `(min(d, clip_m) − offset_m) / scale_m`.
//!
//! Leddar, as a ground profile (`ground`, [`GroundProfile`]): each echo is placed in the ground
//! frame with the Leddar's own mounting ([`LeddarGeometry`]: height `h`, channel depression
//! `θ`): forward `x = d·cos θ`, height above the walker's pavement `z = h − d·sin θ`; the 16
//! inputs are the heights at fixed forward distances `x0_m + k·dx_m` (k = 0..15), interpolated
//! linearly between echoes and held beyond the first and last, clipped to ±`clip_m` and divided
//! by `scale_m`. The inputs then mean the same whatever the mounting height and channel fan. With
//! `no_echo_height_m`, each channel without an echo whose beam would meet a level pavement beyond
//! the farthest echo (at `h / tan θ`) adds a point of that height there: nothing came back where
//! the pavement would have, which past a curb is the usual sign of dark or wet asphalt.
use std::path::Path;

use curb_fs::AtPath;
use image::{DynamicImage, GrayImage, imageops::FilterType};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::spec::{LeddarDistances, LeddarGeometry};

/// Side of the square model image, pixels.
pub const IMAGE_SIZE: usize = 225;
/// Pixels in one model image (225 × 225).
pub const IMAGE_PIXELS: usize = IMAGE_SIZE * IMAGE_SIZE;
/// Number of Leddar M16 channels.
pub const N_CHANNELS: usize = 16;
/// Version of the preprocessing below; bump when any step changes (it keys the frame cache and
/// is written into the model metadata).
pub const PREPROCESS_VERSION: u32 = 1;

/// A preprocessed camera frame: 225×225 gray, row-major, `u8`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayFrame(pub Vec<u8>);

/// Image normalization parameters (the steps before them are fixed, see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImagePreprocess {
    /// Subtracted after scaling to [0, 1].
    pub mean: f32,
    /// Divisor after subtracting the mean (> 0).
    pub std: f32,
    /// Standardize each frame by its own mean and standard deviation instead of `mean` and
    /// `std` (an exposure or gain change of the camera then gives the same input).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub per_frame: bool,
}

impl Default for ImagePreprocess {
    fn default() -> Self {
        ImagePreprocess {
            mean: 0.5,
            std: 0.5,
            per_frame: false,
        }
    }
}

/// Leddar normalization parameters (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeddarPreprocess {
    /// Value a no-echo channel takes before clipping, metres.
    pub no_echo_fill_m: f32,
    /// Distances are clipped to at most this, metres (> 0).
    pub clip_m: f32,
    /// Subtracted after clipping, metres.
    pub offset_m: f32,
    /// Divisor after subtracting the offset, metres (> 0).
    pub scale_m: f32,
    /// Give the network the ground profile instead of the ranges (the four fields above then
    /// only fill a frame without any echo).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground: Option<GroundProfile>,
}

/// The Leddar input as heights above the pavement at fixed forward distances (see the module
/// doc); metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundProfile {
    /// Forward distance of the first input, metres (≥ 0).
    pub x0_m: f32,
    /// Spacing of the 16 inputs, metres (> 0).
    pub dx_m: f32,
    /// Heights are clipped to ±this, metres (> 0).
    pub clip_m: f32,
    /// Divisor of the clipped height, metres (> 0).
    pub scale_m: f32,
    /// Height given to a channel without an echo whose beam would meet a level pavement beyond
    /// the farthest echo, metres, placed at that forward distance: nothing returned the beam
    /// where the pavement would have (dark or wet asphalt past a curb, a drop, open space).
    /// Left out, such channels are skipped and the profile holds the farthest echo's height.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_echo_height_m: Option<f32>,
}

impl Default for GroundProfile {
    /// 0.8–3.8 m ahead every 0.2 m (the walker's beams land 0.93–3.6 m ahead), heights within
    /// ±0.5 m in units of 10 cm (a curb is −1 or so).
    fn default() -> Self {
        GroundProfile {
            x0_m: 0.8,
            dx_m: 0.2,
            clip_m: 0.5,
            scale_m: 0.1,
            no_echo_height_m: None,
        }
    }
}

impl Default for LeddarPreprocess {
    fn default() -> Self {
        LeddarPreprocess {
            no_echo_fill_m: 6.0,
            clip_m: 6.0,
            offset_m: 1.5,
            scale_m: 1.5,
            ground: None,
        }
    }
}

/// Both preprocessing parameter sets; recorded in the model metadata. Their defaults (fixed
/// standardization, the Leddar as ranges) are what a metadata field left out means; a training
/// config states its own.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Preprocess {
    /// Camera image normalization.
    pub image: ImagePreprocess,
    /// Leddar normalization.
    pub leddar: LeddarPreprocess,
}

impl ImagePreprocess {
    /// Check the parameters (std finite and > 0, mean finite).
    pub fn check(&self) -> std::result::Result<(), String> {
        if !(self.std.is_finite() && self.std > 0.0) {
            return Err(format!("image std must be > 0, got {}", self.std));
        }
        if !self.mean.is_finite() {
            return Err(format!("image mean must be finite, got {}", self.mean));
        }
        Ok(())
    }

    /// Normalize a gray frame into `out` (length 225·225, row-major: the [1,225,225] slice of
    /// one frame in the model's [N,1,225,225] input).
    pub fn normalize_into(&self, frame: &[u8], out: &mut [f32]) {
        debug_assert_eq!(frame.len(), out.len());
        let (mean, std) = if self.per_frame {
            frame_mean_std(frame)
        } else {
            (self.mean, self.std)
        };
        let a = 1.0 / (255.0 * std);
        let b = -mean / std;
        for (o, &p) in out.iter_mut().zip(frame) {
            *o = p as f32 * a + b;
        }
    }

    /// Normalize a gray frame into a new vector of 225·225 values.
    pub fn normalize(&self, frame: &GrayFrame) -> Vec<f32> {
        let mut out = vec![0.0; frame.0.len()];
        self.normalize_into(&frame.0, &mut out);
        out
    }
}

/// Smallest standard deviation a frame is divided by under `per_frame` (one gray level), so a
/// frame of one value becomes zeros rather than infinities.
const PER_FRAME_MIN_STD: f64 = 1.0 / 255.0;

/// Mean and standard deviation of a gray frame's values scaled to [0, 1], the standard
/// deviation at least [`PER_FRAME_MIN_STD`]; exact integer sums, so the result does not depend
/// on the order of the pixels.
fn frame_mean_std(frame: &[u8]) -> (f32, f32) {
    if frame.is_empty() {
        return (0.0, PER_FRAME_MIN_STD as f32);
    }
    let (s, s2) = frame.iter().fold((0u64, 0u64), |(s, s2), &p| {
        (s + u64::from(p), s2 + u64::from(p) * u64::from(p))
    });
    let n = frame.len() as f64;
    let mean = s as f64 / n;
    let var = (s2 as f64 / n - mean * mean).max(0.0);
    let std = (var.sqrt() / 255.0).max(PER_FRAME_MIN_STD);
    ((mean / 255.0) as f32, std as f32)
}

impl LeddarPreprocess {
    /// Check the parameters (clip and scale > 0, everything finite).
    pub fn check(&self) -> std::result::Result<(), String> {
        for (name, v) in [
            ("no_echo_fill_m", self.no_echo_fill_m),
            ("clip_m", self.clip_m),
            ("offset_m", self.offset_m),
            ("scale_m", self.scale_m),
        ] {
            if !v.is_finite() {
                return Err(format!("leddar {name} must be finite, got {v}"));
            }
        }
        if self.clip_m <= 0.0 || self.scale_m <= 0.0 {
            return Err("leddar clip_m and scale_m must be > 0".into());
        }
        if let Some(g) = &self.ground {
            let ok = |v: f32| v.is_finite() && v > 0.0;
            if !(g.x0_m.is_finite() && g.x0_m >= 0.0) {
                return Err(format!("leddar ground.x0_m must be ≥ 0, got {}", g.x0_m));
            }
            for (name, v) in [
                ("dx_m", g.dx_m),
                ("clip_m", g.clip_m),
                ("scale_m", g.scale_m),
            ] {
                if !ok(v) {
                    return Err(format!("leddar ground.{name} must be > 0, got {v}"));
                }
            }
            if let Some(z) = g.no_echo_height_m
                && !z.is_finite()
            {
                return Err(format!(
                    "leddar ground.no_echo_height_m must be finite, got {z}"
                ));
            }
        }
        Ok(())
    }

    /// The model's 16 Leddar inputs for one frame, from its distances (metres, channel 1
    /// first) and the mounting of the Leddar that measured them (used by the ground profile).
    pub fn apply(&self, d: &LeddarDistances, geometry: &LeddarGeometry) -> [f32; N_CHANNELS] {
        let mut out = [0.0; N_CHANNELS];
        match &self.ground {
            None => {
                for (o, v) in out.iter_mut().zip(d) {
                    let m = v.unwrap_or(self.no_echo_fill_m).min(self.clip_m);
                    *o = (m - self.offset_m) / self.scale_m;
                }
            }
            Some(g) => {
                let mut profile = ground_points(d, geometry);
                if let Some(z) = g.no_echo_height_m {
                    add_no_echo_points(&mut profile, d, geometry, f64::from(z));
                }
                for (k, o) in out.iter_mut().enumerate() {
                    let x = f64::from(g.x0_m) + f64::from(g.dx_m) * k as f64;
                    let z = height_at(&profile, x) as f32;
                    *o = z.clamp(-g.clip_m, g.clip_m) / g.scale_m;
                }
            }
        }
        out
    }
}

/// The echoes of one frame in the ground frame: (forward distance, height above the walker's
/// pavement), metres, sorted by distance. Channels without an echo, and angles or distances that
/// are not finite, are left out.
pub fn ground_points(d: &LeddarDistances, geometry: &LeddarGeometry) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = d
        .iter()
        .zip(&geometry.channel_depression_deg)
        .filter_map(|(v, &deg)| {
            let r = f64::from((*v)?);
            let t = deg.to_radians();
            let p = (r * t.cos(), geometry.mount_height_m - r * t.sin());
            (p.0.is_finite() && p.1.is_finite()).then_some(p)
        })
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// Add to a sorted ground profile one point `(x, z)` for each channel without an echo whose beam
/// would meet a level pavement (at `x = h / tan θ`) beyond the farthest echo; channels aimed at or
/// above the horizon add none, and neither does a lost echo between two others (the profile
/// bridges it).
fn add_no_echo_points(
    pts: &mut Vec<(f64, f64)>,
    d: &LeddarDistances,
    geometry: &LeddarGeometry,
    z: f64,
) {
    let before = pts.len();
    let farthest = pts.last().map_or(f64::NEG_INFINITY, |p| p.0);
    for (v, &deg) in d.iter().zip(&geometry.channel_depression_deg) {
        if v.is_some() {
            continue;
        }
        let x = geometry.mount_height_m / deg.to_radians().tan();
        if deg > 0.0 && x.is_finite() && x > farthest {
            pts.push((x, z));
        }
    }
    if pts.len() > before {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
}

/// Height of a sorted profile at forward distance `x`: linear between neighbours, held beyond
/// the ends; 0 (flat) without any point.
fn height_at(pts: &[(f64, f64)], x: f64) -> f64 {
    let (Some(first), Some(last)) = (pts.first(), pts.last()) else {
        return 0.0;
    };
    if x <= first.0 {
        return first.1;
    }
    if x >= last.0 {
        return last.1;
    }
    let i = pts.partition_point(|p| p.0 <= x);
    let (a, b) = (pts[i - 1], pts[i]);
    if b.0 - a.0 < 1e-9 {
        return b.1;
    }
    a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
}

/// Decode an image file (PNG or JPEG; format detected from the content) and reduce it to the
/// model's gray 225×225 frame. Corrupt, truncated or 0×0 images are [`Error::Image`].
pub fn load_gray_frame(path: &Path) -> Result<GrayFrame> {
    let bytes = std::fs::read(path).at(path)?;
    decode_gray_frame(&bytes, path)
}

/// [`load_gray_frame`] on bytes already in memory; `path` only names the source in errors.
pub fn decode_gray_frame(bytes: &[u8], path: &Path) -> Result<GrayFrame> {
    let img = image::load_from_memory(bytes).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if img.width() == 0 || img.height() == 0 {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: format!("image is {}×{}", img.width(), img.height()),
        });
    }
    Ok(gray_frame(&img))
}

/// Gray conversion (BT.601) and bilinear resize to 225×225 of a decoded image.
pub fn gray_frame(img: &DynamicImage) -> GrayFrame {
    let gray: GrayImage = match img {
        DynamicImage::ImageLuma8(g) => g.clone(),
        other => {
            let rgb = other.to_rgb8();
            let (w, h) = rgb.dimensions();
            let data = rgb
                .pixels()
                .map(|p| {
                    let [r, g, b] = p.0;
                    (0.299 * r as f32 + 0.587 * g as f32 + 0.114 * b as f32).round() as u8
                })
                .collect();
            // Dimensions match the buffer by construction.
            GrayImage::from_raw(w, h, data).unwrap_or_else(|| GrayImage::new(w, h))
        }
    };
    let side = IMAGE_SIZE as u32;
    let resized = if gray.dimensions() == (side, side) {
        gray
    } else {
        image::imageops::resize(&gray, side, side, FilterType::Triangle)
    };
    GrayFrame(resized.into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_uses_bt601_and_resizes() {
        let img = image::RgbImage::from_pixel(40, 30, image::Rgb([200, 100, 50]));
        let f = gray_frame(&DynamicImage::ImageRgb8(img));
        assert_eq!(f.0.len(), IMAGE_PIXELS);
        let expect = (0.299f32 * 200.0 + 0.587 * 100.0 + 0.114 * 50.0).round() as u8;
        assert!(f.0.iter().all(|&p| p == expect));
    }

    #[test]
    fn normalize_maps_to_minus_one_one() {
        let p = ImagePreprocess::default();
        let mut out = [0.0f32; 3];
        p.normalize_into(&[0, 255, 128], &mut out);
        assert!((out[0] + 1.0).abs() < 1e-6);
        assert!((out[1] - 1.0).abs() < 1e-6);
        assert!(out[2].abs() < 0.01);
    }

    #[test]
    fn per_frame_standardization_ignores_exposure_and_gain() {
        let p = ImagePreprocess {
            per_frame: true,
            ..ImagePreprocess::default()
        };
        let frame: Vec<u8> = (0..IMAGE_PIXELS)
            .map(|i| (40 + (i * 7) % 61) as u8)
            .collect();
        let brighter: Vec<u8> = frame.iter().map(|&v| 2 * v + 10).collect();
        let (mut a, mut b) = (vec![0.0f32; IMAGE_PIXELS], vec![0.0f32; IMAGE_PIXELS]);
        p.normalize_into(&frame, &mut a);
        p.normalize_into(&brighter, &mut b);
        let n = IMAGE_PIXELS as f64;
        let mean = a.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = a
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(mean.abs() < 1e-4, "mean {mean}");
        assert!((var - 1.0).abs() < 1e-4, "variance {var}");
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-4, "exposure changed the input by {worst}");
        // The fixed normalization does see the exposure.
        let fixed = ImagePreprocess::default();
        fixed.normalize_into(&frame, &mut a);
        fixed.normalize_into(&brighter, &mut b);
        assert!((a[0] - b[0]).abs() > 0.1);
        // A frame of one value gives zeros, not infinities.
        p.normalize_into(&vec![77u8; IMAGE_PIXELS], &mut a);
        assert!(a.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn leddar_no_echo_is_filled_not_zero() {
        let p = LeddarPreprocess::default();
        let mut d: LeddarDistances = [Some(1.5); N_CHANNELS];
        d[3] = None;
        d[4] = Some(40.0);
        let v = p.apply(&d, &LeddarGeometry::default());
        assert_eq!(v[0], 0.0);
        assert_eq!(v[3], (6.0 - 1.5) / 1.5);
        assert_eq!(v[4], v[3]);
    }

    /// What a Leddar mounted `h` m high with channels `deg` measures of pavement that is flat
    /// up to 2 m ahead and 12 cm lower (the road) beyond.
    fn curb_scene(h: f64, deg: &[f64]) -> (LeddarDistances, LeddarGeometry) {
        let mut d: LeddarDistances = [None; N_CHANNELS];
        for (o, &a) in d.iter_mut().zip(deg) {
            let t = a.to_radians();
            let on_pavement = h / t.tan() < 2.0;
            let drop = if on_pavement { 0.0 } else { 0.12 };
            *o = Some(((h + drop) / t.sin()) as f32);
        }
        let g = LeddarGeometry {
            mount_height_m: h,
            channel_depression_deg: deg.to_vec(),
            max_range_m: 50.0,
        };
        (d, g)
    }

    #[test]
    fn the_ground_profile_means_the_same_for_another_mounting() {
        let reference: Vec<f64> = (0..16).map(|i| 14.0 + 2.0 * i as f64).collect();
        let other: Vec<f64> = (0..16).map(|i| 16.0 + 2.0 * i as f64).collect();
        let (d1, g1) = curb_scene(0.9, &reference);
        let (d2, g2) = curb_scene(0.75, &other);
        let ground = LeddarPreprocess {
            ground: Some(GroundProfile::default()),
            ..LeddarPreprocess::default()
        };
        let (a, b) = (ground.apply(&d1, &g1), ground.apply(&d2, &g2));
        for k in 0..16 {
            let x = 0.8 + 0.2 * k as f32;
            if x <= 1.6 {
                assert!(
                    a[k].abs() < 1e-3 && b[k].abs() < 1e-3,
                    "x {x}: {} {}",
                    a[k],
                    b[k]
                );
            } else if (2.6..=3.2).contains(&x) {
                // 12 cm below the pavement, in units of 10 cm.
                assert!(
                    (a[k] + 1.2).abs() < 1e-3 && (b[k] + 1.2).abs() < 1e-3,
                    "x {x}"
                );
            }
        }
        // As ranges the two mountings show the same scene as different inputs.
        let range = LeddarPreprocess::default();
        let (ra, rb) = (range.apply(&d1, &g1), range.apply(&d2, &g2));
        assert!(ra.iter().zip(&rb).any(|(p, q)| (p - q).abs() > 0.1));
        // Missing echoes are skipped, a frame without any is flat, and values are clipped.
        let mut d = d1;
        d[0] = None;
        assert!(ground.apply(&d, &g1)[0].abs() < 1e-3);
        assert_eq!(ground.apply(&[None; N_CHANNELS], &g1), [0.0; N_CHANNELS]);
        let wall = [Some(0.5f32); N_CHANNELS];
        assert!(ground.apply(&wall, &g1).iter().all(|&v| v == 5.0));
        let bad = LeddarPreprocess {
            ground: Some(GroundProfile {
                dx_m: 0.0,
                ..GroundProfile::default()
            }),
            ..LeddarPreprocess::default()
        };
        assert!(bad.check().is_err_and(|e| e.contains("ground.dx_m")));
    }

    #[test]
    fn channels_without_an_echo_beyond_the_farthest_one_are_marked_where_they_would_land() {
        let deg: Vec<f64> = (0..16).map(|i| 14.0 + 2.0 * i as f64).collect();
        let (mut d, g) = curb_scene(0.9, &deg);
        let hold = LeddarPreprocess {
            ground: Some(GroundProfile::default()),
            ..LeddarPreprocess::default()
        };
        let mark = LeddarPreprocess {
            ground: Some(GroundProfile {
                no_echo_height_m: Some(-0.5),
                ..GroundProfile::default()
            }),
            ..LeddarPreprocess::default()
        };
        assert!(mark.check().is_ok());
        // With every echo, marking changes nothing.
        assert_eq!(mark.apply(&d, &g), hold.apply(&d, &g));
        // The road beyond the curb returns nothing on the three farthest channels (14°, 16°,
        // 18°: a level pavement would put them 3.61, 3.14 and 2.77 m ahead). The farthest echo
        // (20°, on the road) lies 2.80 m ahead, so 14° and 16° are marked and 18° is not.
        d[..3].fill(None);
        let (h, m) = (hold.apply(&d, &g), mark.apply(&d, &g));
        let at = |x: f32| ((x - 0.8) / 0.2).round() as usize;
        assert!((h[at(3.4)] + 1.2).abs() < 1e-3, "held: {h:?}");
        for x in [3.2, 3.4, 3.6, 3.8] {
            assert_eq!(m[at(x)], -5.0, "x {x}: {m:?}");
        }
        // Between the farthest echo and the first mark the profile runs linearly.
        let expected = (-0.12 + (-0.5 + 0.12) * (3.0 - 2.803) / (3.139 - 2.803)) / 0.1;
        assert!(
            (m[at(3.0)] - expected).abs() < 0.02,
            "{} {expected}",
            m[at(3.0)]
        );
        // Nearer than the farthest echo both read the same.
        assert_eq!(m[..at(2.8)], h[..at(2.8)]);
        // A lost echo between two others is bridged, not marked.
        let mut inner = d;
        inner[8] = None;
        let (hi, mi) = (hold.apply(&inner, &g), mark.apply(&inner, &g));
        assert_eq!(mi[..at(2.8)], hi[..at(2.8)]);
        assert!(mi[..at(2.8)].iter().all(|&v| v > -1.3), "{mi:?}");
        // A frame without any echo reads as nothing returned anywhere.
        assert_eq!(mark.apply(&[None; N_CHANNELS], &g), [-5.0; N_CHANNELS]);
        let bad = LeddarPreprocess {
            ground: Some(GroundProfile {
                no_echo_height_m: Some(f32::NAN),
                ..GroundProfile::default()
            }),
            ..LeddarPreprocess::default()
        };
        assert!(bad.check().is_err_and(|e| e.contains("no_echo_height_m")));
    }
}
