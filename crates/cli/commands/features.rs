//! `curbfuse features`: iGPR curb features of every Leddar frame of a dataset, as CSV (one row per
//! frame: `session,timestamp_ms,label`, then the features; an empty cell where a feature is
//! undefined), and optionally a PNG of one frame's profile.
use std::path::{Path, PathBuf};

use anyhow::Context;
use curb_data::{Dataset, LeddarRecord};
use curb_igpr::leddar::FeatureStatus;
use curb_igpr::{LeddarFeatures, LeddarParams};

use crate::bad_input;
use crate::shared::{dataset_features, leddar_records, read_params, session_extractor};

/// Arguments of `curbfuse features`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Walker-dataset v1 directory.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Output CSV, one row per Leddar frame (required unless only `--plot` is given).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Draw the Leddar frame with this 0-based index (order of leddar.csv / the LJR frames).
    #[arg(long, value_name = "FRAME_INDEX")]
    pub(crate) plot: Option<usize>,
    /// Where the plot goes (default `features_frame<INDEX>.png`).
    #[arg(long, value_name = "FILE.png")]
    pub(crate) plot_out: Option<PathBuf>,
    /// TOML file with iGPR/feature parameters (the `LeddarParams` table; unknown keys are errors).
    #[arg(long)]
    pub(crate) params: Option<PathBuf>,
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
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
        outln!(
            "features: {} frames -> {} ({} with a step; undefined: {} too few returns, {} fit \
             failed, {} implausible ground; {:.1} us/frame)",
            feats.len(),
            out.display(),
            steps,
            count(FeatureStatus::TooFewPoints),
            count(FeatureStatus::FitFailed),
            count(FeatureStatus::Implausible),
            1e6 * secs / feats.len().max(1) as f64
        )?;
    }
    if let Some(idx) = args.plot {
        let Some(rec) = recs.get(idx) else {
            return Err(bad_input(anyhow::anyhow!(
                "--plot {idx}: the dataset has {} Leddar frames (0-based index)",
                recs.len()
            )));
        };
        let a = session_extractor(&ds, rec.session.as_deref(), &params)?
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
        curb_igpr::plot::plot_frame(&path, &a, &title)?;
        outln!("plot: {}", path.display())?;
    }
    Ok(())
}

fn write_csv(path: &Path, recs: &[LeddarRecord], feats: &[LeddarFeatures]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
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
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    // An output failure is not bad input (exit 1, not 2): keep curb-data's error as text only.
    curb_data::write::write_atomic(path, &bytes)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("{}: cannot write", path.display()))
}
