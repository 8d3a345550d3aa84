//! PNG plots: training curves (`results.png`), the confusion matrix (`confusion_matrix.png`,
//! counts and row-normalized) and a grid of the worst misclassified frames with their Leddar
//! profile (`val_errors.png`), the precision–recall curve (`pr_curve.png`) and the reliability
//! diagram (`reliability.png`). Drawn with plotters into an RGB buffer, encoded by `image`.
use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::eval::Evaluation;
use crate::metrics::Report;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn save_rgb(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| plot_err(path, "buffer size"))?;
    img.save(path).map_err(|e| plot_err(path, e))
}

/// One named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend name.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// Draw panels of curves side by side (e.g. loss and accuracy per epoch) into a PNG.
pub fn plot_curves(path: &Path, panels: &[(&str, Vec<Curve>)]) -> Result<()> {
    curb_font::ensure_sans_serif();
    let (pw, h) = (480u32, 360u32);
    let w = pw * panels.len().max(1) as u32;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for ((title, curves), area) in panels.iter().zip(areas) {
            let pts = curves.iter().flat_map(|c| c.points.iter());
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &(x, y) in pts.filter(|(x, y)| x.is_finite() && y.is_finite()) {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
            if x0 > x1 {
                (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
            }
            if x1 - x0 < 1e-9 {
                x1 = x0 + 1.0;
            }
            let pad = ((y1 - y0) * 0.05).max(1e-6);
            let mut chart = ChartBuilder::on(&area)
                .caption(*title, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc("epoch")
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (i, c) in curves.iter().enumerate() {
                let color = Palette99::pick(i).to_rgba();
                chart
                    .draw_series(LineSeries::new(
                        c.points.iter().copied(),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| plot_err(path, e))?
                    .label(c.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    save_rgb(path, w, h, buf)
}

/// Draw the confusion matrix twice: counts and row-normalized.
pub fn plot_confusion(path: &Path, report: &Report) -> Result<()> {
    curb_font::ensure_sans_serif();
    let (w, h) = (800u32, 400u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let names = ["negative", "positive"];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let halves = root.split_evenly((1, 2));
        let c = report.confusion;
        for (k, area) in halves.iter().enumerate() {
            let normalized = k == 1;
            let title = if normalized {
                "confusion (row-normalized)"
            } else {
                "confusion (counts)"
            };
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(0i32..2, 0i32..2)
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(2)
                .y_labels(2)
                .x_desc("predicted")
                .y_desc("truth")
                .x_label_formatter(&|v| match v {
                    0 => names[0].into(),
                    1 => names[1].into(),
                    _ => String::new(),
                })
                .y_label_formatter(&|v| match v {
                    0 => names[1].into(),
                    1 => names[0].into(),
                    _ => String::new(),
                })
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (t, row) in c.iter().enumerate() {
                let total: u64 = row.iter().sum();
                for (p, &v) in row.iter().enumerate() {
                    let frac = if total == 0 {
                        0.0
                    } else {
                        v as f64 / total as f64
                    };
                    let shade = (255.0 * (1.0 - 0.8 * frac)) as u8;
                    let y = 1 - t as i32;
                    let x = p as i32;
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(x, y), (x + 1, y + 1)],
                            RGBColor(shade, shade, 255).filled(),
                        )))
                        .map_err(|e| plot_err(path, e))?;
                    let label = if normalized {
                        format!("{frac:.3}")
                    } else {
                        v.to_string()
                    };
                    let ink = if frac > 0.6 { WHITE } else { BLACK };
                    chart
                        .draw_series(std::iter::once(Text::new(
                            label,
                            (x, y + 1),
                            ("sans-serif", 22).into_font().color(&ink),
                        )))
                        .map_err(|e| plot_err(path, e))?;
                }
            }
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    save_rgb(path, w, h, buf)
}

pub use crate::eval::ErrorFrame;

/// Draw up to 16 misclassified frames in a 4-wide grid: the image with its Leddar profile
/// (distance per channel) underneath. An empty list draws a "no errors" card.
pub fn plot_errors(path: &Path, frames: &[ErrorFrame]) -> Result<()> {
    curb_font::ensure_sans_serif();
    let cols = 4u32;
    let (cw, ch) = (240u32, 360u32);
    let n = frames.len().clamp(1, 16) as u32;
    let rows = n.div_ceil(cols);
    let (w, h) = (cw * cols, ch * rows);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        if frames.is_empty() {
            root.draw(&Text::new(
                "no misclassified frames",
                (20, 20),
                ("sans-serif", 20).into_font(),
            ))
            .map_err(|e| plot_err(path, e))?;
        }
        let cells = root.split_evenly((rows as usize, cols as usize));
        for (f, cell) in frames.iter().take(16).zip(cells) {
            let (top, bottom) = cell.split_vertically(240);
            if let Some(img) = &f.image {
                for (i, &p) in img.iter().enumerate() {
                    let (x, y) = ((i % 225) as i32 + 7, (i / 225) as i32 + 2);
                    top.draw_pixel((x, y), &RGBColor(p, p, p))
                        .map_err(|e| plot_err(path, e))?;
                }
            }
            top.draw(&Text::new(
                f.caption.clone(),
                (4, 228),
                ("sans-serif", 11).into_font(),
            ))
            .map_err(|e| plot_err(path, e))?;
            if let Some(d) = &f.leddar {
                let mut chart = ChartBuilder::on(&bottom)
                    .margin(6)
                    .x_label_area_size(18)
                    .y_label_area_size(30)
                    .build_cartesian_2d(0.5f64..16.5, 0f64..6.0)
                    .map_err(|e| plot_err(path, e))?;
                chart
                    .configure_mesh()
                    .label_style(("sans-serif", 10))
                    .x_labels(8)
                    .y_labels(4)
                    .draw()
                    .map_err(|e| plot_err(path, e))?;
                chart
                    .draw_series(d.iter().enumerate().map(|(c, v)| {
                        let x = c as f64 + 1.0;
                        match v {
                            Some(m) => Circle::new((x, (*m as f64).min(6.0)), 3, BLUE.filled()),
                            None => Circle::new((x, 5.9), 3, RED.stroke_width(1)),
                        }
                    }))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    save_rgb(path, w, h, buf)
}

/// Draw the precision–recall curve of an evaluation (its decision threshold marked) into
/// `pr_path` and the reliability diagram of its probabilities (with the expected calibration
/// error in the title) into `reliability_path`.
pub fn plot_operating(pr_path: &Path, reliability_path: &Path, ev: &Evaluation) -> Result<()> {
    curb_font::ensure_sans_serif();
    let curve = crate::operating::pr_curve(&ev.predictions);
    let at = {
        let c = ev.report.class(curb_data::Label::Positive);
        (c.recall.unwrap_or(0.0), c.precision.unwrap_or(0.0))
    };
    let (w, h) = (520u32, 440u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let path = pr_path;
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let lo = curve
            .iter()
            .filter_map(|p| p.precision)
            .fold(1.0f64, f64::min)
            .min(at.1);
        let y0 = (lo - 0.02).clamp(0.0, 0.98);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "precision–recall (threshold {:.3}: recall {:.4}, precision {:.4})",
                    ev.threshold, at.0, at.1
                ),
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0f64..1.0, y0..1.0)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("recall (positive)")
            .y_desc("precision (positive)")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(LineSeries::new(
                curve
                    .iter()
                    .filter_map(|p| p.precision.map(|q| (p.recall, q))),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(std::iter::once(Circle::new(at, 6, RED.filled())))
            .map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    save_rgb(pr_path, w, h, buf)?;

    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let path = reliability_path;
        let cal = &ev.calibration;
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("reliability (expected calibration error {:.4})", cal.ece),
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("predicted p(positive)")
            .y_desc("share of frames that are positive")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.4)))
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(cal.bins.iter().filter_map(|b| {
                let r = b.positive_rate?;
                Some(Rectangle::new(
                    [(b.lo + 0.005, 0.0), (b.hi - 0.005, r)],
                    BLUE.mix(0.5).filled(),
                ))
            }))
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(cal.bins.iter().filter_map(|b| {
                let m = b.mean_p?;
                let r = b.positive_rate?;
                Some(Circle::new((m, r), 4, RED.filled()))
            }))
            .map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    save_rgb(reliability_path, w, h, buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{Prediction, evaluate};
    use curb_data::Label;

    #[test]
    fn plots_write_decodable_pngs() -> std::result::Result<(), Box<dyn std::error::Error>> {
        let dir = tempfile::tempdir()?;
        let curves = vec![Curve {
            name: "train".into(),
            points: vec![(1.0, 0.7), (2.0, 0.4), (3.0, 0.2)],
        }];
        let p1 = dir.path().join("results.png");
        plot_curves(&p1, &[("loss", curves.clone()), ("accuracy", curves)])?;
        let r = evaluate(&[Prediction::from_logits(
            Label::Positive,
            [1.0, 0.0],
            "x".into(),
            0.5,
        )]);
        let p2 = dir.path().join("cm.png");
        plot_confusion(&p2, &r)?;
        let p3 = dir.path().join("err.png");
        plot_errors(
            &p3,
            &[ErrorFrame {
                image: Some(vec![128; 225 * 225]),
                leddar: Some([Some(1.2); 16]),
                caption: "truth positive".into(),
            }],
        )?;
        let preds: Vec<Prediction> = (0..20)
            .map(|i| {
                let truth = if i % 2 == 0 {
                    Label::Positive
                } else {
                    Label::Negative
                };
                Prediction::from_logits(truth, [0.0, i as f32 - 9.5], String::new(), 0.5)
            })
            .collect();
        let ev = Evaluation {
            report: evaluate(&preds),
            calibration: crate::operating::calibration(&preds, 10),
            predictions: preds,
            policy: None,
            runtime: "test",
            threshold: 0.5,
            operating_point: None,
            errors: Vec::new(),
        };
        let (p4, p5) = (dir.path().join("pr.png"), dir.path().join("rel.png"));
        plot_operating(&p4, &p5, &ev)?;
        for p in [p1, p2, p3, p4, p5] {
            let img = image::open(&p)?;
            assert!(img.width() > 100 && img.height() > 100);
        }
        Ok(())
    }
}
