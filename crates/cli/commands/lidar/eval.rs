//! `curbfuse lidar eval`: precision/recall/F of iGPR and the RANSAC baseline against ground truth.
use std::path::PathBuf;
use std::time::Instant;

use curb_lidar::cloud;
use curb_lidar::eval::{self, Counts, EvalParams};
use curb_lidar::pipeline::{self, Method, MountSpec, SensorChoice};
use curb_lidar::plot::{self, Bev};
use curb_lidar::sim::{self, Truth};

use super::{ScanDir, SensorArgs, lidar_err, params, table, write};
use crate::bad_input;
use crate::progress::Progress;

/// Arguments of `curbfuse lidar eval`.
#[derive(Debug, clap::Args)]
pub(super) struct EvalArgs {
    /// A `lidar simulate` directory (velodyne/*.bin + truth/*.json).
    #[arg(long)]
    data: PathBuf,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Bird's-eye-view PNG of the first frame (iGPR detections; black correct, red false).
    #[arg(long, value_name = "PNG")]
    plot: Option<PathBuf>,
    /// A detection is correct within this horizontal distance of a true curb line, metres.
    #[arg(long, default_value_t = 0.3)]
    tolerance_m: f64,
    /// Only detections and true samples within this range count, metres.
    #[arg(long, default_value_t = 40.0)]
    max_range_m: f64,
    #[command(flatten)]
    sensor: SensorArgs,
}

#[derive(Default)]
struct Tally {
    frames: usize,
    igpr: Counts,
    ransac: Counts,
}

/// Run `lidar eval`.
pub(super) fn evaluate(a: EvalArgs) -> anyhow::Result<()> {
    let table = table(&a.sensor)?;
    let p = params(&a.sensor)?;
    let fit = curb_lidar::profile::default_fit(&p.profile).map_err(lidar_err)?;
    if !(a.tolerance_m > 0.0 && a.max_range_m > 0.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--tolerance-m and --max-range-m must be > 0"
        )));
    }
    let ep = EvalParams {
        tolerance_m: a.tolerance_m,
        max_range_m: a.max_range_m,
        ..EvalParams::default()
    };
    let files = ScanDir::list(&a.data)?.scans;
    let truth_dir = a.data.join("truth");
    // A simulated directory records its mount height: the detector is scored, not the
    // estimate of the mounting (unless the options say otherwise).
    let mut spec = a.sensor.mount();
    let manifest = a.data.join("scenes.json");
    if spec.height_m.is_none() && manifest.is_file() {
        let m: sim::Manifest = sim::read_json(&manifest).map_err(lidar_err)?;
        if let Some(h) = m.mount_height_m {
            spec = MountSpec {
                height_m: Some(h),
                roll_deg: Some(spec.roll_deg.unwrap_or(0.0)),
                pitch_deg: Some(spec.pitch_deg.unwrap_or(0.0)),
            };
        }
    }
    let mut all = Tally::default();
    let mut by: std::collections::BTreeMap<&'static str, Tally> = Default::default();
    let (mut pts, mut secs) = (0usize, 0f64);
    let mut synthetic = true;
    let mut prog = Progress::new("eval", files.len() as u64);
    for (k, f) in files.iter().enumerate() {
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tp = truth_dir.join(format!("{stem}.json"));
        let truth: Truth = sim::read_json(&tp).map_err(lidar_err)?;
        synthetic &= truth.synthetic;
        let c = cloud::read_cloud(f, &table).map_err(lidar_err)?;
        // The sensor model and its parameters as `lidar detect` chooses them.
        let q = SensorChoice::of(a.sensor.sensor, &c.points).params(&p);
        let t0 = Instant::now();
        let (di, _) = pipeline::detect_scan(&c.points, Method::Igpr, &q, &*fit, &spec);
        secs += t0.elapsed().as_secs_f64();
        pts += c.points.len();
        let (dr, _) = pipeline::detect_scan(&c.points, Method::Ransac, &q, &*fit, &spec);
        let (ci, cr) = (
            eval::score_frame(&di.curbs, &truth, &ep),
            eval::score_frame(&dr.curbs, &truth, &ep),
        );
        for t in [&mut all, by.entry(truth.scene.name()).or_default()] {
            t.frames += 1;
            t.igpr.add(&ci);
            t.ransac.add(&cr);
        }
        if k == 0
            && let Some(pl) = &a.plot
        {
            let correct = eval::correct_mask(&di.curbs, &truth, &ep);
            let title = format!(
                "{}{} {} — iGPR: P {:.2} R {:.2} F {:.2}",
                if truth.synthetic { "synthetic " } else { "" },
                truth.scene.name(),
                truth.layout,
                ci.precision(),
                ci.recall(),
                ci.f()
            );
            let bev = Bev {
                points: &c.points,
                obstacle: &di.obstacle,
                truth: &truth.polylines,
                curbs: &di.curbs,
                correct: &correct,
                title: &title,
                extent_m: a.max_range_m,
            };
            plot::bev_png(pl, &bev, 900).map_err(lidar_err)?;
        }
        prog.set(k as u64 + 1, "");
    }
    prog.finish();
    let pps = if secs > 0.0 { pts as f64 / secs } else { 0.0 };
    let label = if synthetic {
        "SYNTHETIC scans (simulated, not real data)"
    } else {
        "scans"
    };
    outln!(
        "{label}: curb points, correct within {} m of the true curb line; recall over visible ring crossings (found by a correct same-ring detection within {} m); range ≤ {} m; {} frames",
        a.tolerance_m,
        ep.recall_radius_m,
        a.max_range_m,
        all.frames
    )?;
    outln!(
        "{:<9} {:<7} {:>6} {:>9} {:>7} {:>7}",
        "scene",
        "method",
        "frames",
        "precision",
        "recall",
        "F"
    )?;
    let mut rows = vec![("all", &all)];
    rows.extend(by.iter().map(|(k, v)| (*k, v)));
    for (name, t) in &rows {
        for (mname, c) in [("igpr", &t.igpr), ("ransac", &t.ransac)] {
            outln!(
                "{:<9} {:<7} {:>6} {:>9.3} {:>7.3} {:>7.3}",
                name,
                mname,
                t.frames,
                c.precision(),
                c.recall(),
                c.f()
            )?;
        }
    }
    let threads = rayon::current_num_threads();
    outln!(
        "iGPR detect: {:.0} points/s, {:.1} ms/frame ({} threads, {} build)",
        pps,
        if all.frames > 0 {
            secs * 1e3 / all.frames as f64
        } else {
            0.0
        },
        threads,
        crate::build_profile()
    )?;
    if let Some(j) = &a.json {
        let by_scene: serde_json::Map<String, serde_json::Value> = by
            .iter()
            .map(|(k, t)| ((*k).to_string(), serde_json::json!({"igpr": t.igpr.to_json(), "ransac": t.ransac.to_json(), "frames": t.frames})))
            .collect();
        let v = serde_json::json!({
            "synthetic": synthetic,
            "note": if synthetic { "numbers from simulated scans (curbfuse lidar simulate), not real data" } else { "" },
            "tolerance_m": a.tolerance_m,
            "max_range_m": a.max_range_m,
            "recall_radius_m": ep.recall_radius_m,
            "igpr": all.igpr.to_json(),
            "ransac": all.ransac.to_json(),
            "by_scene": by_scene,
            "frames": all.frames,
            "points_per_s": pps,
            "threads": threads,
            "profile": crate::build_profile(),
        });
        let s = serde_json::to_string_pretty(&v)?;
        write(j, &s)?;
    }
    Ok(())
}
