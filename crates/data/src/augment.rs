//! Training augmentation. Camera, on the 225×225 gray `u8` frame: one inverse-mapped affine warp
//! (rotation, shift, zoom, shear, a left–right mirror; bilinear, edges replicated), then
//! brightness/contrast and gamma through one lookup table, then an optional separable Gaussian
//! blur. Leddar, on the ranges before preprocessing: a per-frame calibration offset, range noise
//! and lost echoes ([`AugmentConfig::apply_leddar`]; off by default). Seeded by the caller's RNG,
//! so the same seed gives the same frame.
//!
//! | Name | Default | Purpose | Range |
//! |---|---|---|---|
//! | `enabled` | true | master switch | bool |
//! | `rotation_deg` | 2 | rotation drawn in ±value, degrees | [0, 180] |
//! | `shift_frac` | 0.02 | shift in ±value × 225 px, each axis | [0, 0.5] |
//! | `zoom` | 0.03 | scale drawn in [1 − value, 1 + value] | [0, 0.9] |
//! | `shear_deg` | 0 | horizontal shear in ±value, degrees | [0, 45] |
//! | `flip` | 0 | probability of a left–right mirror; 0 = off | [0, 1] |
//! | `brightness` | 0.2 | offset in ±value × 255 | [0, 1] |
//! | `contrast` | 0.2 | gain about mid-gray in [1 − value, 1 + value] | [0, 1] |
//! | `gamma` | 0.3 | tone curve `v^γ` on [0, 1] after brightness/contrast, ln γ in ±ln(1 + value) (another camera's transfer curve); 0 = off | [0, 3] |
//! | `blur_prob` | 0.2 | probability of a blur | [0, 1] |
//! | `blur_sigma_max` | 1.5 | blur σ drawn in [0.3, value], pixels | [0.3, 10] |
//! | `leddar_bias_m` | 0 | one offset for all 16 ranges of a frame, drawn in ±value, metres | [0, 0.2] |
//! | `leddar_noise_m` | 0 | Gaussian noise added to each echo's range, std, metres | [0, 0.2] |
//! | `leddar_dropout` | 0 | probability that an echo is lost (no echo) | [0, 0.5] |
//!
//! The geometric defaults are mild on purpose: the label depends on where the curb lies (1–3 m
//! ahead, under 60° to the walking direction), so a warp that moves it (a 10 % vertical shift
//! takes a curb at 3 m to anywhere in about 2–5 m) turns labels wrong. On the simulated default
//! dataset, 2 epochs with these defaults reach val acc 0.9885 against 0.9855 with the Keras-style
//! 10° / 0.1 / 0.1 / 5°. A left–right mirror keeps the label (a curb ahead stays ahead, one at
//! the side stays at the side, under the same angle) and leaves the Leddar as it is: its 16
//! channels are fanned vertically, in the walker's plane of symmetry.
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::preprocess::IMAGE_SIZE;
use crate::spec::LeddarDistances;

/// Training augmentation parameters (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Master switch; `false` copies frames unchanged.
    pub enabled: bool,
    /// Largest rotation, degrees (drawn in ±value).
    pub rotation_deg: f32,
    /// Largest shift as a fraction of the side (drawn in ±value per axis).
    pub shift_frac: f32,
    /// Largest relative zoom (scale drawn in [1 − zoom, 1 + zoom]).
    pub zoom: f32,
    /// Largest horizontal shear, degrees (drawn in ±value).
    pub shear_deg: f32,
    /// Probability of mirroring the frame left to right (0 draws nothing, so the random streams
    /// of runs without it are unchanged).
    pub flip: f32,
    /// Largest brightness offset as a fraction of 255 (drawn in ±value).
    pub brightness: f32,
    /// Largest relative contrast change (gain drawn in [1 − value, 1 + value]).
    pub contrast: f32,
    /// Largest relative gamma change: each frame's values `v` in [0, 1] become `v^γ` with ln γ
    /// drawn in ±ln(1 + value) (a camera's tone curve; 0 draws nothing, so the random streams
    /// of runs without it are unchanged).
    pub gamma: f32,
    /// Probability of a Gaussian blur.
    pub blur_prob: f32,
    /// Largest blur σ, pixels.
    pub blur_sigma_max: f32,
    /// Largest range offset of a frame's Leddar echoes, metres (the M16's accuracy is ±5 cm).
    pub leddar_bias_m: f32,
    /// Standard deviation of the noise added to each Leddar echo's range, metres.
    pub leddar_noise_m: f32,
    /// Probability that a Leddar echo is lost.
    pub leddar_dropout: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            enabled: true,
            rotation_deg: 2.0,
            shift_frac: 0.02,
            zoom: 0.03,
            shear_deg: 0.0,
            flip: 0.0,
            brightness: 0.2,
            contrast: 0.2,
            gamma: 0.3,
            blur_prob: 0.2,
            blur_sigma_max: 1.5,
            leddar_bias_m: 0.0,
            leddar_noise_m: 0.0,
            leddar_dropout: 0.0,
        }
    }
}

/// Smallest blur σ drawn, pixels.
const BLUR_SIGMA_MIN: f32 = 0.3;

impl AugmentConfig {
    /// No augmentation at all.
    pub fn disabled() -> Self {
        AugmentConfig {
            enabled: false,
            ..Default::default()
        }
    }

    /// Check every field against its range (`Err` names the field).
    pub fn check(&self) -> std::result::Result<(), String> {
        self.check_field().map_err(|(key, m)| format!("{key} {m}"))
    }

    /// [`AugmentConfig::check`] with the key (`augment.<field>`) and the message apart.
    pub fn check_field(&self) -> std::result::Result<(), (String, String)> {
        let ranges = [
            ("rotation_deg", self.rotation_deg, 0.0, 180.0),
            ("shift_frac", self.shift_frac, 0.0, 0.5),
            ("zoom", self.zoom, 0.0, 0.9),
            ("shear_deg", self.shear_deg, 0.0, 45.0),
            ("flip", self.flip, 0.0, 1.0),
            ("brightness", self.brightness, 0.0, 1.0),
            ("contrast", self.contrast, 0.0, 1.0),
            ("gamma", self.gamma, 0.0, 3.0),
            ("blur_prob", self.blur_prob, 0.0, 1.0),
            ("blur_sigma_max", self.blur_sigma_max, BLUR_SIGMA_MIN, 10.0),
            ("leddar_bias_m", self.leddar_bias_m, 0.0, 0.2),
            ("leddar_noise_m", self.leddar_noise_m, 0.0, 0.2),
            ("leddar_dropout", self.leddar_dropout, 0.0, 0.5),
        ];
        for (name, v, lo, hi) in ranges {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err((
                    format!("augment.{name}"),
                    format!("must be in [{lo}, {hi}], got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// Augment one 225×225 frame `src` into `dst` (both 225·225 bytes). Draws a fixed number of
    /// values from `rng` per call regardless of the outcome, so streams stay aligned.
    pub fn apply<R: Rng + ?Sized>(&self, src: &[u8], dst: &mut [u8], rng: &mut R) {
        let n = IMAGE_SIZE;
        debug_assert_eq!(src.len(), n * n);
        debug_assert_eq!(dst.len(), n * n);
        if !self.enabled || src.len() != n * n || dst.len() != n * n {
            let k = src.len().min(dst.len());
            dst[..k].copy_from_slice(&src[..k]);
            return;
        }
        let mut sym = |m: f32| m * rng.random_range(-1.0f32..=1.0);
        let rot = sym(self.rotation_deg).to_radians();
        let shear = sym(self.shear_deg).to_radians();
        let scale = 1.0 + sym(self.zoom);
        let tx = sym(self.shift_frac) * n as f32;
        let ty = sym(self.shift_frac) * n as f32;
        let bright = sym(self.brightness) * 255.0;
        let gain = 1.0 + sym(self.contrast);
        let gamma = if self.gamma > 0.0 {
            sym((1.0 + self.gamma).ln()).exp()
        } else {
            1.0
        };
        let blur_draw: f32 = rng.random();
        let sigma_u: f32 = rng.random();
        let mirror = self.flip > 0.0 && rng.random::<f32>() < self.flip;

        // Forward map (about the centre): p' = R · Sh · S · p + t. Inverse: p = M⁻¹ (p' − t).
        let (s, c) = rot.sin_cos();
        let k = shear.tan();
        // R · Sh where Sh = [[1, k], [0, 1]], then times scale.
        let m = [
            [c * scale, (c * k - s) * scale],
            [s * scale, (s * k + c) * scale],
        ];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let inv = if det.abs() > 1e-6 {
            [
                [m[1][1] / det, -m[0][1] / det],
                [-m[1][0] / det, m[0][0] / det],
            ]
        } else {
            [[1.0, 0.0], [0.0, 1.0]]
        };
        // The mirror acts on the source: x − centre changes sign before the warp reads it.
        let inv = if mirror {
            [[-inv[0][0], -inv[0][1]], inv[1]]
        } else {
            inv
        };
        warp_bilinear(src, dst, n, inv, tx, ty);

        let mut lut = [0u8; 256];
        for (v, o) in lut.iter_mut().enumerate() {
            let x = ((v as f32 - 127.5) * gain + 127.5 + bright).clamp(0.0, 255.0);
            let x = if gamma == 1.0 {
                x
            } else {
                255.0 * (x / 255.0).powf(gamma)
            };
            *o = x.round().clamp(0.0, 255.0) as u8;
        }
        for p in dst.iter_mut() {
            *p = lut[*p as usize];
        }

        if blur_draw < self.blur_prob {
            let sigma = BLUR_SIGMA_MIN + sigma_u * (self.blur_sigma_max - BLUR_SIGMA_MIN);
            gaussian_blur(dst, n, sigma.max(BLUR_SIGMA_MIN));
        }
    }

    /// Whether [`AugmentConfig::apply_leddar`] changes anything.
    pub fn augments_leddar(&self) -> bool {
        self.enabled
            && (self.leddar_bias_m > 0.0 || self.leddar_noise_m > 0.0 || self.leddar_dropout > 0.0)
    }

    /// Perturb one frame's 16 Leddar ranges (metres, `None` = no echo) in place: one offset in
    /// ±`leddar_bias_m` for the frame, Gaussian noise of std `leddar_noise_m` per echo, each echo
    /// lost with probability `leddar_dropout`; a range stays ≥ 0. Draws 1 + 2·16 values from
    /// `rng` whatever the outcome; does nothing (and draws nothing) when
    /// [`AugmentConfig::augments_leddar`] is false.
    pub fn apply_leddar<R: Rng + ?Sized>(&self, ranges: &mut LeddarDistances, rng: &mut R) {
        if !self.augments_leddar() {
            return;
        }
        let bias = self.leddar_bias_m * rng.random_range(-1.0f32..=1.0);
        for r in ranges.iter_mut() {
            let noise: f32 = rng.sample(StandardNormal);
            let lost = rng.random::<f32>() < self.leddar_dropout;
            *r = match *r {
                Some(d) if !lost => Some((d + bias + self.leddar_noise_m * noise).max(0.0)),
                _ => None,
            };
        }
    }
}

/// Separable Gaussian blur in place (radius ⌈3σ⌉, edges replicated). Hand-written rather than
/// `imageproc::filter::gaussian_blur_f32`, which converts whole images to f32 and allocates per
/// call: this keeps one blur under ~0.2 ms on 225×225.
fn gaussian_blur(img: &mut [u8], n: usize, sigma: f32) {
    let r = (3.0 * sigma).ceil() as usize;
    let mut k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let x = i as f32 - r as f32;
            (-x * x / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    // Loops are ordered tap-outer, pixel-inner so the compiler vectorizes them.
    let mut tmp = vec![0f32; n * n];
    let mut pad = vec![0f32; n + 2 * r];
    for y in 0..n {
        let row = &img[y * n..(y + 1) * n];
        for (i, p) in pad.iter_mut().enumerate() {
            *p = row[i.saturating_sub(r).min(n - 1)] as f32;
        }
        let out = &mut tmp[y * n..(y + 1) * n];
        for (j, w) in k.iter().enumerate() {
            for (o, p) in out.iter_mut().zip(&pad[j..j + n]) {
                *o += w * p;
            }
        }
    }
    let mut acc = vec![0f32; n];
    for y in 0..n {
        acc.fill(0.0);
        for (j, w) in k.iter().enumerate() {
            let yy = (y + j).saturating_sub(r).min(n - 1);
            for (a, t) in acc.iter_mut().zip(&tmp[yy * n..(yy + 1) * n]) {
                *a += w * t;
            }
        }
        for (o, a) in img[y * n..(y + 1) * n].iter_mut().zip(&acc) {
            *o = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

/// `dst(x, y) = src(inv · ((x, y) − centre − t) + centre)`, bilinear, edges replicated.
fn warp_bilinear(src: &[u8], dst: &mut [u8], n: usize, inv: [[f32; 2]; 2], tx: f32, ty: f32) {
    let cen = (n as f32 - 1.0) / 2.0;
    let maxc = (n - 1) as f32;
    for y in 0..n {
        let v = y as f32 - cen - ty;
        // Source coordinates at x = 0, then step by the first column of `inv` per pixel.
        let u0 = -cen - tx;
        let mut sx = inv[0][0] * u0 + inv[0][1] * v + cen;
        let mut sy = inv[1][0] * u0 + inv[1][1] * v + cen;
        let row = &mut dst[y * n..(y + 1) * n];
        for o in row.iter_mut() {
            let fx = sx.clamp(0.0, maxc);
            let fy = sy.clamp(0.0, maxc);
            let x0 = fx as usize;
            let y0 = fy as usize;
            let x1 = (x0 + 1).min(n - 1);
            let y1 = (y0 + 1).min(n - 1);
            let ax = fx - x0 as f32;
            let ay = fy - y0 as f32;
            let p00 = src[y0 * n + x0] as f32;
            let p01 = src[y0 * n + x1] as f32;
            let p10 = src[y1 * n + x0] as f32;
            let p11 = src[y1 * n + x1] as f32;
            let top = p00 + (p01 - p00) * ax;
            let bot = p10 + (p11 - p10) * ax;
            *o = (top + (bot - top) * ay + 0.5) as u8;
            sx += inv[0][0];
            sy += inv[1][0];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn frame() -> Vec<u8> {
        (0..IMAGE_SIZE * IMAGE_SIZE)
            .map(|i| ((i % IMAGE_SIZE) * 255 / IMAGE_SIZE) as u8)
            .collect()
    }

    /// Augmentation switched on with every range zero.
    fn all_ranges_zero() -> AugmentConfig {
        AugmentConfig {
            rotation_deg: 0.0,
            shift_frac: 0.0,
            zoom: 0.0,
            shear_deg: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            gamma: 0.0,
            blur_prob: 0.0,
            ..Default::default()
        }
    }

    #[test]
    fn leddar_augmentation_offsets_noises_and_drops_echoes_at_its_rates() {
        let base: LeddarDistances =
            std::array::from_fn(|k| (k != 3).then_some(1.0 + 0.1 * k as f32));
        // Off by default: nothing changes and nothing is drawn.
        let mut r = base;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        AugmentConfig::default().apply_leddar(&mut r, &mut rng);
        assert_eq!(r, base);
        assert_eq!(
            rng.random::<u64>(),
            ChaCha8Rng::seed_from_u64(5).random::<u64>()
        );

        // The offset alone moves every echo of a frame by the same amount within its range.
        let bias = AugmentConfig {
            leddar_bias_m: 0.05,
            ..Default::default()
        };
        let mut moved = 0;
        for seed in 0..50 {
            let mut r = base;
            bias.apply_leddar(&mut r, &mut ChaCha8Rng::seed_from_u64(seed));
            let d: Vec<f32> = r
                .iter()
                .zip(&base)
                .filter_map(|(a, b)| Some(a.as_ref()? - b.as_ref()?))
                .collect();
            assert_eq!(d.len(), 15, "the offset lost or made an echo");
            assert!(
                d.iter()
                    .all(|x| (x - d[0]).abs() < 1e-5 && x.abs() <= 0.05 + 1e-6)
            );
            moved += usize::from(d[0].abs() > 0.01);
        }
        assert!(moved > 30, "{moved} of 50 frames moved by more than 1 cm");

        // Noise and losses: the empirical std and loss rate over many echoes.
        let noisy = AugmentConfig {
            leddar_noise_m: 0.03,
            leddar_dropout: 0.1,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let (mut lost, mut kept, mut s2) = (0usize, 0usize, 0f64);
        for _ in 0..1000 {
            let mut r = base;
            noisy.apply_leddar(&mut r, &mut rng);
            assert!(r[3].is_none(), "an echo appeared where none was");
            for (a, b) in r.iter().zip(&base).filter(|(_, b)| b.is_some()) {
                match (a, b) {
                    (Some(a), Some(b)) => {
                        kept += 1;
                        s2 += f64::from(a - b).powi(2);
                    }
                    _ => lost += 1,
                }
            }
        }
        let rate = lost as f64 / 15_000.0;
        let std = (s2 / kept as f64).sqrt();
        assert!((0.09..0.11).contains(&rate), "loss rate {rate}");
        assert!((0.028..0.032).contains(&std), "noise std {std}");
        assert!(
            AugmentConfig {
                leddar_dropout: 0.6,
                ..Default::default()
            }
            .check()
            .is_err_and(|m| m.contains("augment.leddar_dropout"))
        );
    }

    #[test]
    fn flip_mirrors_each_row_exactly_at_its_rate() {
        let n = IMAGE_SIZE;
        // A frame that no mirror maps onto itself: values rise along x, and differ by row.
        let src: Vec<u8> = (0..n * n).map(|i| ((i % n) + 7 * (i / n)) as u8).collect();
        let mirrored: Vec<u8> = (0..n * n)
            .map(|i| src[(i / n) * n + (n - 1 - i % n)])
            .collect();
        let mut dst = vec![0; src.len()];
        let always = AugmentConfig {
            flip: 1.0,
            ..all_ranges_zero()
        };
        always.apply(&src, &mut dst, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(dst, mirrored);

        let half = AugmentConfig {
            flip: 0.5,
            ..all_ranges_zero()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut flipped = 0;
        for _ in 0..400 {
            half.apply(&src, &mut dst, &mut rng);
            if dst == mirrored {
                flipped += 1;
            } else {
                assert_eq!(dst, src, "neither the frame nor its mirror");
            }
        }
        // Binomial(400, 0.5): 200 ± 10 (one sd); this band is ±5 sd.
        assert!((150..=250).contains(&flipped), "{flipped} of 400 mirrored");
        assert!(
            AugmentConfig {
                flip: 1.5,
                ..Default::default()
            }
            .check()
            .is_err_and(|m| m.contains("augment.flip"))
        );
    }

    #[test]
    fn identity_when_all_ranges_zero() {
        let cfg = all_ranges_zero();
        let src = frame();
        let mut dst = vec![0; src.len()];
        cfg.apply(&src, &mut dst, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(src, dst);
    }

    #[test]
    fn gamma_bends_the_tones_but_keeps_black_and_their_order() {
        let cfg = AugmentConfig {
            gamma: 1.0,
            ..all_ranges_zero()
        };
        let src = frame();
        let mut dst = vec![0; src.len()];
        let mut bent = 0;
        for seed in 0..8 {
            cfg.apply(&src, &mut dst, &mut ChaCha8Rng::seed_from_u64(seed));
            let mut map = [None::<u8>; 256];
            for (&s, &d) in src.iter().zip(&dst) {
                assert!(
                    map[s as usize].is_none_or(|m| m == d),
                    "one value, two outputs"
                );
                map[s as usize] = Some(d);
            }
            let seen: Vec<(usize, u8)> = (0..256).filter_map(|v| map[v].map(|d| (v, d))).collect();
            assert_eq!(seen.first(), Some(&(0, 0)));
            assert!(
                seen.windows(2).all(|w| w[0].1 <= w[1].1),
                "tones out of order"
            );
            // The mid tones move by more than a rounding step when γ is away from 1.
            bent += usize::from(seen.iter().any(|&(v, d)| (v as i32 - d as i32).abs() > 8));
        }
        assert!(bent >= 4, "gamma left {} of 8 frames unbent", 8 - bent);
    }

    #[test]
    fn seeded_deterministic_and_changes_the_frame() {
        let cfg = AugmentConfig {
            blur_prob: 1.0,
            ..Default::default()
        };
        let src = frame();
        let mut a = vec![0; src.len()];
        let mut b = vec![0; src.len()];
        let mut c = vec![0; src.len()];
        cfg.apply(&src, &mut a, &mut ChaCha8Rng::seed_from_u64(5));
        cfg.apply(&src, &mut b, &mut ChaCha8Rng::seed_from_u64(5));
        cfg.apply(&src, &mut c, &mut ChaCha8Rng::seed_from_u64(6));
        assert_eq!(a, b);
        assert_ne!(a, src);
        assert_ne!(a, c);
    }

    #[test]
    fn pure_shift_moves_pixels() {
        let cfg = AugmentConfig {
            shift_frac: 0.1,
            ..all_ranges_zero()
        };
        let mut src = vec![0u8; IMAGE_SIZE * IMAGE_SIZE];
        src[112 * IMAGE_SIZE + 112] = 255;
        let mut dst = vec![0; src.len()];
        cfg.apply(&src, &mut dst, &mut ChaCha8Rng::seed_from_u64(9));
        let sum: u32 = dst.iter().map(|&p| p as u32).sum();
        assert!((200..=300).contains(&sum), "mass kept under a shift: {sum}");
        assert_eq!(dst[112 * IMAGE_SIZE + 112], 0, "the bright pixel moved");
    }

    #[test]
    fn blur_keeps_flat_images_and_spreads_a_dot() {
        let n = IMAGE_SIZE;
        let mut flat = vec![77u8; n * n];
        gaussian_blur(&mut flat, n, 1.5);
        assert!(flat.iter().all(|&p| p == 77));
        let mut dot = vec![0u8; n * n];
        dot[100 * n + 100] = 255;
        gaussian_blur(&mut dot, n, 1.0);
        assert!(dot[100 * n + 100] < 100 && dot[100 * n + 101] > 0 && dot[101 * n + 100] > 0);
        assert_eq!(dot[100 * n + 101], dot[100 * n + 99], "symmetric");
    }

    #[test]
    fn check_rejects_out_of_range() {
        assert!(AugmentConfig::default().check().is_ok());
        let bad = AugmentConfig {
            blur_prob: 1.5,
            ..Default::default()
        };
        assert!(bad.check().is_err_and(|e| e.contains("blur_prob")));
        let bad = AugmentConfig {
            rotation_deg: f32::NAN,
            ..Default::default()
        };
        assert!(bad.check().is_err());
    }

    #[test]
    fn toml_unknown_key_is_an_error() {
        let ok: Result<AugmentConfig, _> = toml::from_str("rotation_deg = 3.0");
        assert!(ok.is_ok_and(|c| c.rotation_deg == 3.0 && c.zoom == 0.03));
        let bad: Result<AugmentConfig, _> = toml::from_str("rotate = 3.0");
        assert!(bad.is_err());
    }
}
