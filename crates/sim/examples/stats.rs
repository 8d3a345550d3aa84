//! Scene statistics over many frames (no rendering): label shares, scene kinds, and how often
//! the Leddar footprint (default 0.93–3.61 m ahead on flat ground) actually reaches an edge with
//! a drop.
//! `cargo run --release -p curb-sim --example stats -- 20000`
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).map_or(Ok(20000), |s| s.parse())?;
    let cfg = curb_sim::SimConfig::default();
    let far = cfg.leddar.mount_height_m / cfg.leddar.channel_depression_deg[0].to_radians().tan();
    let sim = curb_sim::Simulator::new(cfg)?;
    let mut sc = curb_sim::Scratch::default();
    let mut px = Vec::new();
    let mut kinds: BTreeMap<(&str, String), (u64, u64)> = BTreeMap::new();
    let (mut outl, mut drop, mut chans) = (0u64, 0u64, 0u64);
    for i in 0..n {
        let f = sim.frame_parts(0, i, false, &mut sc, &mut px);
        let seen = f.truth.step_distance_m.is_some_and(|d| f64::from(d) < far);
        let e = kinds
            .entry((f.truth.kind.as_str(), f.label.to_string()))
            .or_default();
        e.0 += 1;
        e.1 += u64::from(seen);
        outl += f.truth.outlier.iter().filter(|o| **o).count() as u64;
        drop += f.truth.leddar.no_echo.iter().filter(|o| **o).count() as u64;
        chans += 16;
    }
    println!("{n} frames; Leddar footprint reaches {far:.2} m ahead");
    for ((k, l), (c, s)) in &kinds {
        println!(
            "{k:>9} {l:>8}: {c:6} frames, edge with a drop inside the Leddar footprint in {s}"
        );
    }
    println!(
        "outlier channels {:.2} %, no-echo channels {:.2} %",
        100.0 * outl as f64 / chans as f64,
        100.0 * drop as f64 / chans as f64
    );
    Ok(())
}
