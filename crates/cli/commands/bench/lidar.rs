//! `curbfuse bench lidar`: end-to-end time of one ~120k-point synthetic HDL-64E frame through the
//! curb detector (partition, iGPR road profile, labels, candidates) on a fixed thread count, and
//! the RANSAC baseline beside it. Numbers are from synthetic scans.
use std::time::Instant;

use curb_lidar::pipeline::{self, DetectParams, Method};
use curb_lidar::sim::{self, SceneMix, SensorModel};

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

/// Run the benchmark and print the result.
pub(crate) fn run(a: Args) -> anyhow::Result<()> {
    let (npts, ig, rs) = measure(&a)?;
    let profile = if cfg!(debug_assertions) {
        "dev profile (curb-lidar and its dependencies as in release)"
    } else {
        "release"
    };
    outln!(
        "lidar detect on synthetic HDL-64E frames: {} frames, {:.0} points/frame, {} thread(s), {profile}",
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
