//! Tuning and timing tool: simulate N frames in memory and score iGPR and RANSAC per scene
//! (synthetic numbers), with a miss / false-positive breakdown (by what the ray hit and range,
//! and by where it lies: beside a driveway or kerb ramp, on the verge, elsewhere):
//! `cargo run -p curb-lidar --example lidar_eval -- FRAMES [SEED] [--params FILE.toml]
//! [--urban|--residential] [--plot] [--bench]`. `--params` takes the detection parameter file
//! of `curbfuse lidar detect --params` (`curbfuse lidar params` prints the defaults); `--urban`
//! urban frames only (`--residential` residential ones); `--plot` BEV PNGs in the system temp
//! directory; `--bench` time detection only (wall and process CPU time; run with
//! `RAYON_NUM_THREADS=1` for the one-core figure).
use std::time::Instant;

use curb_lidar::eval::{self, Counts, EvalParams};
use curb_lidar::pipeline::{self, DetectParams, Method};
use curb_lidar::sim::{self, SceneMix, SensorModel, Truth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let flag = |f: &str| a.iter().any(|x| x == f);
    let params_file = a
        .iter()
        .position(|x| x == "--params")
        .map(|i| a.get(i + 1).cloned().ok_or("--params needs a file"))
        .transpose()?;
    let positional: Vec<&String> = a
        .iter()
        .enumerate()
        .filter(|(i, x)| !x.starts_with("--") && (*i == 0 || a[i - 1] != "--params"))
        .map(|(_, x)| x)
        .collect();
    let n: usize = positional.first().and_then(|s| s.parse().ok()).unwrap_or(6);
    let seed: u64 = positional.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let p = match &params_file {
        Some(f) => curb_lidar::params::read_params(std::path::Path::new(f))?,
        None => DetectParams::default(),
    };
    let mix = if flag("--urban") {
        SceneMix::Urban
    } else if flag("--residential") {
        SceneMix::Residential
    } else {
        SceneMix::Mixed
    };
    let fit = curb_lidar::profile::default_fit(&p.profile)?;
    let sensor = SensorModel::default();
    if flag("--bench") {
        let frames: Vec<_> = (0..n)
            .map(|i| sim::simulate_frame(seed, i, mix, &sensor))
            .collect();
        let cpu = || -> f64 {
            // utime + stime of the whole process, clock ticks (100 Hz).
            let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
            let f: Vec<&str> = s
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect();
            let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
            (t(11) + t(12)) / 100.0
        };
        for m in [Method::Igpr, Method::Ransac] {
            let reps = 10;
            let (c0, t0) = (cpu(), Instant::now());
            let mut pts = 0;
            for f in &frames {
                for _ in 0..reps {
                    std::hint::black_box(pipeline::detect(&f.points, m, &p, &*fit));
                    pts += f.points.len();
                }
            }
            let (wall, cpus) = (t0.elapsed().as_secs_f64(), cpu() - c0);
            let k = (frames.len() * reps) as f64;
            println!(
                "{} {:.1} ms/frame wall, {:.1} ms/frame CPU, {:.0} points/frame, {:.0} points/s (CPU), {} threads",
                m.name(),
                wall * 1e3 / k,
                cpus * 1e3 / k,
                pts as f64 / k,
                pts as f64 / cpus,
                rayon::current_num_threads()
            );
        }
        return Ok(());
    }
    let ep = EvalParams::default();
    let mut tot: std::collections::BTreeMap<(&str, &str), Counts> = Default::default();
    let (mut pts, mut secs) = (0usize, 0.0);
    let mut miss: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
    let mut fp: std::collections::BTreeMap<(String, &str), usize> = Default::default();
    let mut fp_place: std::collections::BTreeMap<&str, usize> = Default::default();
    for i in 0..n {
        let t0 = Instant::now();
        let f = sim::simulate_frame(seed, i, mix, &sensor);
        let tsim = t0.elapsed().as_secs_f64();
        let t = Truth {
            synthetic: true,
            scene: f.scene.kind,
            layout: f.scene.layout.clone(),
            curb_height_m: f.scene.curb_height_m,
            polylines: f.truth.clone(),
            visible: f.visible.clone(),
            seed,
            points: f.points.len(),
        };
        let mut line = format!(
            "frame {i} {:?} {} curb {:.2} pts {} sim {:.2}s",
            f.scene.kind,
            f.scene.layout,
            t.curb_height_m.max(f.scene.barrier_height_m),
            f.points.len(),
            tsim
        );
        for m in [Method::Igpr, Method::Ransac] {
            let t0 = Instant::now();
            let d = pipeline::detect(&f.points, m, &p, &*fit);
            let dt = t0.elapsed().as_secs_f64();
            if m == Method::Igpr {
                pts += f.points.len();
                secs += dt;
            }
            let c = eval::score_frame(&d.curbs, &t, &ep);
            if m == Method::Igpr {
                for v in t
                    .visible
                    .iter()
                    .filter(|v| (v[0] * v[0] + v[1] * v[1]).sqrt() <= 40.0)
                {
                    let found = d.curbs.iter().any(|c| {
                        c.ring as f64 == v[2]
                            && ((c.x as f64 - v[0]).powi(2) + (c.y as f64 - v[1]).powi(2)).sqrt()
                                <= 1.0
                    });
                    if found {
                        continue;
                    }
                    let near = (0..f.points.len())
                        .filter(|&k| f.points[k].ring as f64 == v[2])
                        .min_by(|&a, &b| {
                            let da = (f.points[a].x as f64 - v[0]).powi(2)
                                + (f.points[a].y as f64 - v[1]).powi(2);
                            let db = (f.points[b].x as f64 - v[0]).powi(2)
                                + (f.points[b].y as f64 - v[1]).powi(2);
                            da.total_cmp(&db)
                        });
                    let why = match near {
                        Some(k) if d.obstacle[k] => "labelled-obstacle",
                        Some(_) => "labelled-road",
                        None => "no-point",
                    };
                    let bucket = if (v[0] * v[0] + v[1] * v[1]).sqrt() < 15.0 {
                        "near"
                    } else {
                        "far"
                    };
                    *miss.entry((why, bucket)).or_insert(0usize) += 1;
                }
                let ok = eval::correct_mask(&d.curbs, &t, &ep);
                for (cp, good) in d.curbs.iter().zip(&ok) {
                    if !good && cp.range_m <= 40.0 {
                        let k = format!("{:?}", f.hits[cp.index]);
                        let bucket = if cp.range_m < 15.0 { "near" } else { "far" };
                        *fp.entry((k, bucket)).or_insert(0usize) += 1;
                        // Where it lies in the scene: beside a lowered stretch of curb
                        // (driveway, kerb ramp), on the verge's band behind the curb, or
                        // elsewhere.
                        let (x, y) = (f64::from(cp.x), f64::from(cp.y));
                        let off = f.scene.road_dist(x, y).0;
                        let place = if f.scene.is_lowered(x, y) {
                            "driveway-or-ramp"
                        } else if f.scene.verge.as_ref().is_some_and(|v| v.covers(off)) {
                            "verge"
                        } else {
                            "elsewhere"
                        };
                        *fp_place.entry(place).or_insert(0usize) += 1;
                    }
                }
            }
            if flag("--plot") {
                let correct = eval::correct_mask(&d.curbs, &t, &ep);
                let title = format!("synthetic frame {i} {}", m.name());
                let bev = curb_lidar::plot::Bev {
                    points: &f.points,
                    obstacle: &d.obstacle,
                    truth: &t.polylines,
                    curbs: &d.curbs,
                    correct: &correct,
                    title: &title,
                    extent_m: 30.0,
                };
                curb_lidar::plot::bev_png(
                    &std::env::temp_dir().join(format!("bev_{i}_{}.png", m.name())),
                    &bev,
                    1000,
                )?;
            }
            line += &format!(
                " | {} P {:.2} R {:.2} F {:.2} ({} det, {} vis, rel {}) {:.0}ms",
                m.name(),
                c.precision(),
                c.recall(),
                c.f(),
                c.detections,
                c.samples,
                d.reliable_segments,
                dt * 1e3
            );
            let sc = f.scene.kind.name();
            tot.entry((sc, m.name())).or_default().add(&c);
            tot.entry(("all", m.name())).or_default().add(&c);
        }
        println!("{line}");
    }
    for ((s, m), c) in &tot {
        println!(
            "SYNTHETIC {s:8} {m:7} P {:.3} R {:.3} F {:.3}",
            c.precision(),
            c.recall(),
            c.f()
        );
    }
    println!("igpr misses: {miss:?}");
    println!("igpr false positives by hit kind and range: {fp:?}");
    println!("igpr false positives by place: {fp_place:?}");
    println!(
        "igpr {:.0} points/s ({:.1} ms/frame, {} threads)",
        pts as f64 / secs,
        secs * 1e3 / n as f64,
        rayon::current_num_threads()
    );
    Ok(())
}
