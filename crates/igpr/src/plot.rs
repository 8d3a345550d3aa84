//! PNG of one Leddar frame's iGPR analysis: the returns, the profile ±2σ, inliers and outliers
//! and the detected step. Drawn with plotters into an RGB buffer, saved with `image`.
use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::leddar::LeddarAnalysis;

fn plot_err(path: &Path, message: String) -> Error {
    Error::Plot {
        path: path.to_path_buf(),
        message,
    }
}

/// Draw points, the iGPR profile ±2σ, inliers vs outliers and the step into a PNG.
pub fn plot_frame(path: &Path, a: &LeddarAnalysis, title: &str) -> Result<()> {
    curb_font::ensure_sans_serif();
    let (w, h) = (900u32, 600u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let draw = |buf: &mut [u8]| -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let xmax = a.points.iter().map(|p| p.x_m).fold(1.0, f64::max) + 0.3;
        let zmin = a.points.iter().map(|p| p.z_m).fold(-0.2, f64::min) - 0.05;
        let zmax = a.points.iter().map(|p| p.z_m).fold(0.15, f64::max) + 0.05;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..xmax, zmin..zmax)?;
        chart
            .configure_mesh()
            .x_desc("forward distance x (m)")
            .y_desc("height z above pavement (m)")
            .draw()?;
        if let Some(fit) = &a.fit {
            let grid: Vec<f64> = (0..=200).map(|i| xmax * i as f64 / 200.0).collect();
            let (m, v) = fit.predict(&grid);
            let sn2 = fit.theta.sigma_n * fit.theta.sigma_n;
            let band: Vec<(f64, f64)> = grid
                .iter()
                .zip(m.iter().zip(&v))
                .map(|(&x, (&mu, &var))| (x, mu + 2.0 * (var + sn2).sqrt()))
                .chain(
                    grid.iter()
                        .zip(m.iter().zip(&v))
                        .rev()
                        .map(|(&x, (&mu, &var))| (x, mu - 2.0 * (var + sn2).sqrt())),
                )
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    RGBColor(120, 160, 230).mix(0.3).filled(),
                )))?
                .label("profile ±2σ")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 5), (x + 18, y + 5)],
                        RGBColor(120, 160, 230).mix(0.3).filled(),
                    )
                });
            chart
                .draw_series(LineSeries::new(
                    grid.iter().copied().zip(m.iter().copied()),
                    BLUE.stroke_width(2),
                ))?
                .label("iGPR mean")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
            let inl: Vec<(f64, f64)> = a
                .points
                .iter()
                .zip(&fit.inliers)
                .filter(|(_, i)| **i)
                .map(|(p, _)| (p.x_m, p.z_m))
                .collect();
            let out: Vec<(f64, f64)> = a
                .points
                .iter()
                .zip(&fit.inliers)
                .filter(|(_, i)| !**i)
                .map(|(p, _)| (p.x_m, p.z_m))
                .collect();
            chart
                .draw_series(
                    inl.iter()
                        .map(|&p| Circle::new(p, 5, GREEN.mix(0.9).filled())),
                )?
                .label("inliers")
                .legend(|(x, y)| Circle::new((x + 9, y), 5, GREEN.filled()));
            chart
                .draw_series(out.iter().map(|&p| Cross::new(p, 7, RED.stroke_width(2))))?
                .label("outliers")
                .legend(|(x, y)| Cross::new((x + 9, y), 6, RED.stroke_width(2)));
        } else {
            chart.draw_series(
                a.points
                    .iter()
                    .map(|p| Circle::new((p.x_m, p.z_m), 5, BLACK.filled())),
            )?;
        }
        if let (Some(d), Some(hh)) = (a.features.step_distance_m, a.features.step_height_m) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(d, 0.0), (d, -hh)],
                    MAGENTA.stroke_width(3),
                )))?
                .label(format!("step {:.3} m at {:.2} m", hh, d))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], MAGENTA));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw(&mut buf).map_err(|e| plot_err(path, format!("cannot draw: {e}")))?;
    let img = image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| plot_err(path, "plot buffer has the wrong size".into()))?;
    img.save(path)
        .map_err(|e| plot_err(path, format!("cannot write PNG: {e}")))
}

#[cfg(test)]
mod tests {
    use curb_data::LeddarGeometry;

    use crate::{FeatureExtractor, LeddarParams};

    type R = std::result::Result<(), Box<dyn std::error::Error>>;

    #[test]
    fn plot_of_a_step_frame_is_a_drawn_png() -> R {
        let g = LeddarGeometry::default();
        let mut d = [None; curb_data::N_CHANNELS];
        for (c, a) in g.channel_depression_deg.iter().enumerate() {
            let (s, t) = (a.to_radians().sin(), a.to_radians().tan());
            let drop = if g.mount_height_m / t > 1.0 {
                0.12
            } else {
                0.0
            };
            d[c] = Some(((g.mount_height_m + drop) / s) as f32);
        }
        let a = FeatureExtractor::new(&g, LeddarParams::default())?.analyse(&d)?;
        assert!(a.fit.is_some());
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("frame.png");
        super::plot_frame(&path, &a, "step frame")?;
        let img = image::open(&path)?.to_rgb8();
        assert_eq!(img.dimensions(), (900, 600));
        // The iGPR mean is drawn in pure blue, the step in magenta.
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        assert!(count([0, 0, 255]) > 100, "no mean line");
        assert!(count([255, 0, 255]) > 20, "no step marker");
        // An unwritable path is an error, not a panic.
        let bad = dir.path().join("missing").join("frame.png");
        assert!(matches!(
            super::plot_frame(&bad, &a, "x"),
            Err(crate::Error::Plot { .. })
        ));
        Ok(())
    }
}
