//! `curbfuse features`: iGPR curb features of every Leddar frame of a dataset, as CSV (one row per
//! frame: `session,timestamp_ms,label`, then the features; an empty cell where a feature is
//! undefined), and optionally a PNG of one frame's profile.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::Context;
use curb_data::{Dataset, Label, LeddarRecord};
use curb_igpr::leddar::{FeatureStatus, LeddarAnalysis};
use curb_igpr::{FeatureExtractor, LeddarFeatures, LeddarParams};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::bad_input;

/// Arguments of `curbfuse features`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Walker-dataset v1 directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Output CSV, one row per Leddar frame (required unless only `--plot` is given).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw the Leddar frame with this 0-based index (order of leddar.csv / the LJR frames).
    #[arg(long, value_name = "FRAME_INDEX")]
    pub plot: Option<usize>,
    /// Where the plot goes (default `features_frame<INDEX>.png`).
    #[arg(long, value_name = "FILE.png")]
    pub plot_out: Option<PathBuf>,
    /// TOML file with iGPR/feature parameters (the `LeddarParams` table; unknown keys are errors).
    #[arg(long)]
    pub params: Option<PathBuf>,
}

/// Read `LeddarParams` from a TOML file (missing keys take their defaults).
pub fn read_params(path: &Path) -> anyhow::Result<LeddarParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))
        .map_err(bad_input)?;
    let params: LeddarParams = toml::from_str(&text)
        .with_context(|| format!("{}: bad iGPR parameters", path.display()))
        .map_err(bad_input)?;
    // Range checks now, so the error names this file rather than the dataset.
    FeatureExtractor::new(&curb_data::LeddarGeometry::default(), params.clone())
        .with_context(|| format!("{}: bad iGPR parameters", path.display()))
        .map_err(bad_input)?;
    Ok(params)
}

/// Features of every Leddar frame of `ds`, in record order. Fails (bad input) on an invalid
/// distance or geometry, naming the frame's line.
pub fn dataset_features(
    ds: &Dataset,
    params: &LeddarParams,
) -> anyhow::Result<Vec<LeddarFeatures>> {
    let recs = leddar_records(ds)?;
    let ex = FeatureExtractor::new(&ds.geometry(), params.clone())
        .context("dataset.toml [leddar]")
        .map_err(bad_input)?;
    recs.iter()
        .map(|r| {
            ex.features(&r.distances)
                .with_context(|| format!("Leddar frame at line {}", r.line))
                .map_err(bad_input)
        })
        .collect()
}

fn leddar_records(ds: &Dataset) -> anyhow::Result<&[LeddarRecord]> {
    match &ds.leddar {
        Some(r) => Ok(r),
        None => Err(bad_input(anyhow::anyhow!(
            "{}: the dataset has no Leddar stream (leddar.csv or LJR)",
            ds.root.display()
        ))),
    }
}

/// Baseline predictions for `curbfuse compare`: fit the iGPR logistic baseline on the
/// features of `train` (features + labels) and predict `val`.
pub fn baseline(
    train: &[(LeddarFeatures, Label)],
    val: &[LeddarFeatures],
) -> anyhow::Result<Vec<(Label, f64)>> {
    Ok(curb_igpr::baseline_predict(train, val)?)
}

/// Run the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.out.is_none() && args.plot.is_none() {
        return Err(bad_input(anyhow::anyhow!(
            "give --out FILE.csv and/or --plot FRAME_INDEX"
        )));
    }
    let params = match &args.params {
        Some(p) => read_params(p)?,
        None => LeddarParams::default(),
    };
    let ds = Dataset::open(&args.data)?;
    let recs = leddar_records(&ds)?;
    let ex = FeatureExtractor::new(&ds.geometry(), params.clone())
        .context("dataset.toml [leddar]")
        .map_err(bad_input)?;

    if let Some(out) = &args.out {
        let t0 = std::time::Instant::now();
        let feats = dataset_features(&ds, &params)?;
        let secs = t0.elapsed().as_secs_f64();
        write_csv(out, recs, &feats)?;
        let count = |s: FeatureStatus| feats.iter().filter(|f| f.status == s).count();
        let steps = feats
            .iter()
            .filter(|f| f.step_detected == Some(true))
            .count();
        println!(
            "features: {} frames -> {} ({} with a step; undefined: {} too few returns, {} fit \
             failed, {} implausible ground; {:.1} us/frame)",
            feats.len(),
            out.display(),
            steps,
            count(FeatureStatus::TooFewPoints),
            count(FeatureStatus::FitFailed),
            count(FeatureStatus::Implausible),
            1e6 * secs / feats.len().max(1) as f64
        );
    }
    if let Some(idx) = args.plot {
        let Some(rec) = recs.get(idx) else {
            return Err(bad_input(anyhow::anyhow!(
                "--plot {idx}: the dataset has {} Leddar frames (0-based index)",
                recs.len()
            )));
        };
        let a = ex
            .analyse(&rec.distances)
            .with_context(|| format!("Leddar frame at line {}", rec.line))
            .map_err(bad_input)?;
        let path = args
            .plot_out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("features_frame{idx}.png")));
        let title = format!(
            "frame {idx} ({}, {})",
            rec.session.as_deref().unwrap_or("-"),
            rec.label
        );
        plot_frame(&path, &a, ds.geometry().mount_height_m, &title)?;
        println!("plot: {}", path.display());
    }
    Ok(())
}

fn write_csv(path: &Path, recs: &[LeddarRecord], feats: &[LeddarFeatures]) -> anyhow::Result<()> {
    let tmp = path.with_extension("csv.tmp");
    let write = || -> anyhow::Result<()> {
        let f = std::fs::File::create(&tmp)?;
        let mut w = csv::Writer::from_writer(std::io::BufWriter::new(f));
        let mut header = vec!["session", "timestamp_ms", "label"];
        header.extend(LeddarFeatures::CSV_COLUMNS);
        w.write_record(&header)?;
        for (r, f) in recs.iter().zip(feats) {
            let mut row = vec![
                r.session.clone().unwrap_or_default(),
                r.timestamp_ms.map_or(String::new(), |t| t.to_string()),
                r.label.to_string(),
            ];
            row.extend(f.csv_cells());
            w.write_record(&row)?;
        }
        let mut inner = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
        inner.flush()?;
        inner.get_ref().sync_all()?;
        Ok(())
    };
    write().with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("{}: cannot rename into place", path.display()))?;
    Ok(())
}

const FONT: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();

/// Draw points, the iGPR profile ±2σ, inliers vs outliers and the step into a PNG.
pub fn plot_frame(
    path: &Path,
    a: &LeddarAnalysis,
    mount_height_m: f64,
    title: &str,
) -> anyhow::Result<()> {
    FONT_ONCE.call_once(|| {
        // Without the font only the text is missing; the plot is still drawn.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let (w, h) = (900u32, 600u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let draw = |buf: &mut [u8]| -> Result<(), Box<dyn std::error::Error>> {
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
        let _ = mount_height_m;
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
    draw(&mut buf).map_err(|e| anyhow::anyhow!("{}: cannot draw: {e}", path.display()))?;
    let img = image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| anyhow::anyhow!("{}: plot buffer has the wrong size", path.display()))?;
    img.save(path)
        .with_context(|| format!("{}: cannot write PNG", path.display()))?;
    Ok(())
}
