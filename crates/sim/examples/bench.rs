//! Simulator throughput without the CLI: `cargo run --release -p curb-sim --example bench -- 4000`.
//! Writes a dataset into a temp dir (PNG + CSVs) and prints frames/s, then a one-thread
//! breakdown (scene + Leddar, rendering, PNG encoding).
use std::time::Instant;

use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

/// CPU time of this thread, seconds (from /proc; wall-clock numbers lie on a loaded machine).
fn thread_cpu() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(0.0, |ns| ns * 1e-9)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: u64 = std::env::args().nth(1).map_or(Ok(4000), |s| s.parse())?;
    let cfg = curb_sim::SimConfig::default();
    let dir = tempfile::tempdir()?;
    let t = Instant::now();
    let s = curb_sim::simulate(&cfg, dir.path(), frames, 0, &mut |_| {})?;
    let secs = t.elapsed().as_secs_f64();
    println!(
        "dataset: {} frames in {secs:.2} s on {} threads = {:.0} frames/s ({} positive)",
        s.frames,
        rayon::current_num_threads(),
        s.frames as f64 / secs,
        s.positives
    );
    let sim = curb_sim::Simulator::new(cfg)?;
    let mut sc = curb_sim::Scratch::default();
    let mut px = Vec::new();
    let n: u64 = std::env::args().nth(2).map_or(Ok(1000), |s| s.parse())?;
    let c0 = thread_cpu();
    let t = Instant::now();
    for i in 0..n {
        let _ = sim.frame_parts(0, i, false, &mut sc, &mut px);
    }
    let t_scene = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    for i in 0..n {
        let _ = sim.frame_parts(0, i, true, &mut sc, &mut px);
    }
    let t_render = t.elapsed().as_secs_f64() / n as f64 - t_scene;
    let mut png = Vec::new();
    let t = Instant::now();
    for _ in 0..n {
        png.clear();
        PngEncoder::new_with_quality(&mut png, CompressionType::Fast, FilterType::Sub)
            .write_image(&px, 225, 225, image::ExtendedColorType::L8)?;
    }
    let t_png = t.elapsed().as_secs_f64() / n as f64;
    let cpu = (thread_cpu() - c0) / n as f64;
    println!(
        "one thread, per frame (wall): scene+leddar {:.3} ms, render {:.3} ms, png {:.3} ms ({} bytes); CPU time of all three {:.3} ms",
        t_scene * 1e3,
        t_render * 1e3,
        t_png * 1e3,
        png.len(),
        cpu * 1e3
    );
    Ok(())
}
