//! Bird's-eye-view PNG of one scan: road and obstacle points, true curb lines, correct and false
//! curb detections. Drawn with plotters into an RGB buffer, saved with `image`.
use std::path::Path;

use plotters::prelude::*;

use crate::candidates::CurbPoint;
use crate::cloud::Point;
use crate::error::{Error, Result};
use crate::sim::Polyline;

/// What to draw.
#[derive(Debug, Clone, Copy)]
pub struct Bev<'a> {
    /// Scan points.
    pub points: &'a [Point],
    /// Obstacle flag per point (empty: all drawn as road).
    pub obstacle: &'a [bool],
    /// True curb lines (may be empty).
    pub truth: &'a [Polyline],
    /// Detections.
    pub curbs: &'a [CurbPoint],
    /// Correct flag per detection (empty: unknown, drawn red).
    pub correct: &'a [bool],
    /// Title (say "synthetic" for simulated scans).
    pub title: &'a str,
    /// Half size of the square view, metres.
    pub extent_m: f64,
}

fn err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Draw `bev` into a `size`×`size` PNG at `path`.
pub fn bev_png(path: &Path, bev: &Bev, size: u32) -> Result<()> {
    curb_font::ensure_sans_serif();
    let (w, h) = (size, size);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let e = bev.extent_m;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| err(path, x))?;
        // The title's font shrinks (down to 9 px) until the title fits the picture's width.
        let mut title_px = 16;
        while title_px > 9 {
            let style = TextStyle::from(("sans-serif", title_px).into_font());
            let (tw, _) = root
                .estimate_text_size(bev.title, &style)
                .map_err(|x| err(path, x))?;
            if tw + 16 <= w {
                break;
            }
            title_px -= 1;
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(bev.title, ("sans-serif", title_px))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(36)
            .build_cartesian_2d(-e..e, -e..e)
            .map_err(|x| err(path, x))?;
        chart
            .configure_mesh()
            .x_desc("right of the sensor, m (−y)")
            .y_desc("forward, m (x)")
            .label_style(("sans-serif", 11))
            .disable_mesh()
            .draw()
            .map_err(|x| err(path, x))?;
        let road = RGBColor(190, 190, 190);
        let obst = RGBColor(90, 90, 110);
        // Left is drawn to the left: plot (−y, x).
        chart
            .draw_series(
                bev.points
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| (p.x as f64).abs() < e && (p.y as f64).abs() < e)
                    .map(|(i, p)| {
                        let o = bev.obstacle.get(i).copied().unwrap_or(false);
                        Pixel::new((-(p.y as f64), p.x as f64), if o { obst } else { road })
                    }),
            )
            .map_err(|x| err(path, x))?;
        for l in bev.truth {
            chart
                .draw_series(LineSeries::new(
                    l.points
                        .iter()
                        .map(|p| (-p[1], p[0]))
                        .filter(|(a, b)| a.abs() < e && b.abs() < e),
                    GREEN.stroke_width(2),
                ))
                .map_err(|x| err(path, x))?;
        }
        chart
            .draw_series(bev.curbs.iter().enumerate().map(|(i, c)| {
                let ok = bev.correct.get(i).copied().unwrap_or(false);
                Circle::new(
                    (-(c.y as f64), c.x as f64),
                    2,
                    if ok { BLACK.filled() } else { RED.filled() },
                )
            }))
            .map_err(|x| err(path, x))?;
        root.present().map_err(|x| err(path, x))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| err(path, "buffer size"))?;
    img.save(path).map_err(|x| err(path, x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_title_shrinks_to_fit_the_picture() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bev.png");
        let title =
            "nuscenes_n015_LIDAR_TOP_1532402927647951.pcd.bin — 55 curb points (igpr, hdl-32e)";
        let bev = Bev {
            points: &[],
            obstacle: &[],
            truth: &[],
            curbs: &[],
            correct: &[],
            title,
            extent_m: 40.0,
        };
        let size = 450;
        bev_png(&path, &bev, size).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        // Ink in the title's rows, and none in the outer 3 columns on either side: at 16 px
        // this title is wider than the picture and runs off both edges.
        let inked = |x: u32, y: u32| img.get_pixel(x, y).0.iter().any(|&v| v < 200);
        let rows = 0..20;
        assert!(
            rows.clone().any(|y| (0..size).any(|x| inked(x, y))),
            "no title drawn"
        );
        for y in rows {
            for x in (0..3).chain(size - 3..size) {
                assert!(!inked(x, y), "title ink at column {x}, row {y}");
            }
        }
    }
}
