//! `curbfuse bench lidar`: end-to-end time of one ~120k-point synthetic HDL-64E frame through the
//! curb detector (partition, iGPR road profile, labels, candidates) on a fixed thread count, and
//! the RANSAC baseline beside it; with `--data DIR`, the time of every real scan in DIR
//! (mounting estimate, levelling and detection; reading excluded).
use std::path::PathBuf;
use std::time::Instant;

use curb_lidar::cloud::{self, LaserTable};
use curb_lidar::pipeline::{self, DetectParams, Method, MountSpec, SensorChoice};
use curb_lidar::sensor::SensorKind;
use curb_lidar::sim::{self, SceneMix, SensorModel};

use crate::bad_input;

/// Arguments of `curbfuse bench lidar`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Distinct synthetic frames (alternating urban / highway).
    #[arg(long, default_value_t = 4)]
    pub(crate) frames: usize,
    /// Timed repetitions per frame (after one warm-up).
    #[arg(long, default_value_t = 5)]
    pub(crate) reps: usize,
    /// Worker threads for detection (1 = the one-core goal).
    #[arg(long, default_value_t = 1)]
    pub(crate) threads: usize,
    /// Seed of the frames.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Time the scans of this directory (.bin, .pcd.bin, .pcd, .csv) instead of synthetic
    /// frames.
    #[arg(long, value_name = "DIR")]
    pub(crate) data: Option<PathBuf>,
}

/// One method's timing.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub(crate) struct Timing {
    /// Median milliseconds per frame.
    pub(crate) ms_per_frame: f64,
    /// Points per second at that median.
    pub(crate) points_per_s: f64,
}

/// Time detection; returns (mean points per frame, iGPR timing, RANSAC timing).
pub(crate) fn measure(a: &Args) -> anyhow::Result<(f64, Timing, Timing)> {
    let sensor = SensorModel::default();
    let frames: Vec<_> = (0..a.frames.max(1))
        .map(|i| sim::simulate_frame(a.seed, i, SceneMix::Mixed, &sensor))
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let p = DetectParams::default();
    let fit = curb_lidar::profile::default_fit(&p.profile)?;
    let npts = frames.iter().map(|f| f.points.len()).sum::<usize>() as f64 / frames.len() as f64;
    let time = |m: Method| -> Timing {
        let mut per_pt = Vec::new();
        for f in &frames {
            pool.install(|| pipeline::detect(&f.points, m, &p, &*fit));
            for _ in 0..a.reps.max(1) {
                let t = Instant::now();
                let d = pool.install(|| pipeline::detect(&f.points, m, &p, &*fit));
                std::hint::black_box(&d);
                per_pt.push(t.elapsed().as_secs_f64() / f.points.len() as f64);
            }
        }
        per_pt.sort_by(f64::total_cmp);
        let med = per_pt[per_pt.len() / 2];
        Timing {
            ms_per_frame: med * npts * 1e3,
            points_per_s: 1.0 / med,
        }
    };
    Ok((npts, time(Method::Igpr), time(Method::Ransac)))
}

/// One real scan's timing.
struct RealTiming {
    name: String,
    points: usize,
    sensor: &'static str,
    /// Median, fastest and slowest run, milliseconds.
    ms: f64,
    min_ms: f64,
    max_ms: f64,
}

/// Time every scan of `dir`; also says which reference CSVs were left out.
fn measure_real(a: &Args, dir: &std::path::Path) -> anyhow::Result<(Vec<RealTiming>, String)> {
    let listed = crate::commands::lidar::ScanDir::list(dir)?;
    let skipped = listed.skipped();
    let files = listed.scans;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let p = DetectParams::default();
    let fit = curb_lidar::profile::default_fit(&p.profile)?;
    let mut out = Vec::new();
    for f in &files {
        let c = cloud::read_cloud(f, &LaserTable::hdl64e()).map_err(bad_input)?;
        let choice = SensorChoice::of(None, &c.points);
        let (kind, q) = (choice.kind(), choice.params(&p));
        let spec = MountSpec::default();
        let run = || pipeline::detect_scan(&c.points, Method::Igpr, &q, &*fit, &spec);
        pool.install(run);
        let mut t: Vec<f64> = (0..a.reps.max(1))
            .map(|_| {
                let t0 = Instant::now();
                std::hint::black_box(pool.install(run));
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(f64::total_cmp);
        out.push(RealTiming {
            name: f
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            points: c.points.len(),
            sensor: kind.map_or("unknown", SensorKind::name),
            ms: t[t.len() / 2],
            min_ms: t[0],
            max_ms: t[t.len() - 1],
        });
    }
    Ok((out, skipped))
}

/// Run the benchmark and print the result.
pub(crate) fn run(a: Args) -> anyhow::Result<()> {
    if let Some(dir) = &a.data {
        let (r, skipped) = measure_real(&a, dir)?;
        outln!(
            "lidar detect on {} scans of {}{skipped}: median (fastest–slowest) of {} runs each, {} thread(s), {} build",
            r.len(),
            dir.display(),
            a.reps.max(1),
            a.threads,
            crate::build_profile()
        )?;
        for t in &r {
            outln!(
                "{:<52} {:>7} points {:<8} {:7.1} ms ({:.1}–{:.1})",
                t.name,
                t.points,
                t.sensor,
                t.ms,
                t.min_ms,
                t.max_ms
            )?;
        }
        let worst = r.iter().map(|t| t.ms).fold(0.0, f64::max);
        outln!("slowest {worst:.1} ms (goal ≤ 50 ms a frame on one core)")?;
        return Ok(());
    }
    let (npts, ig, rs) = measure(&a)?;
    let profile = crate::build_profile();
    outln!(
        "lidar detect on synthetic HDL-64E frames: {} frames, {:.0} points/frame, {} thread(s), {profile} build",
        a.frames,
        npts,
        a.threads
    )?;
    outln!(
        "igpr   {:7.1} ms/frame {:>12.0} points/s (goal ≤ 50 ms on one core)",
        ig.ms_per_frame,
        ig.points_per_s
    )?;
    outln!(
        "ransac {:7.1} ms/frame {:>12.0} points/s",
        rs.ms_per_frame,
        rs.points_per_s
    )?;
    Ok(())
}
