//! `curbfuse bench igpr`: accuracy of the Leddar iGPR features on simulated frames (the
//! simulator knows the true step and which returns are spurious), one row per noise setting
//! (the configured sensors, and domain variety: each walk its own Leddar mounting, range bias,
//! noise growing with range and at weak echoes, dropouts, spurious echoes and litter), each
//! walk scored with its own mounting geometry; and timings: µs per frame of
//! features at fixed θ, and exact GP fit + predict at N = 500 (the problem bench/gp_bench.py
//! times with scikit-learn / numpy on the same machine).
use std::path::PathBuf;
use std::time::Instant;

use curb_igpr::robust::median;
use curb_igpr::score::{ChannelTruth, FrameTruth, Scorer};
use curb_igpr::{FeatureExtractor, GpParams, LeddarParams, Theta};
use curb_sim::Simulator;

use crate::shared::{load_config, read_params, sim_error};

/// Arguments of `curbfuse bench igpr`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Simulated frames to evaluate.
    #[arg(long, default_value_t = 3000)]
    pub(crate) frames: u64,
    /// Simulator seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Simulator configuration (TOML); defaults when omitted.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Spurious-return probability per channel for the outlier-recall run (overrides the
    /// config's `leddar.spurious_probability`, so enough outliers are injected to measure;
    /// the variety setting draws its own per walk).
    #[arg(long, default_value_t = 0.03)]
    pub(crate) spurious: f64,
    /// iGPR/feature parameters (TOML, `LeddarParams`).
    #[arg(long)]
    pub(crate) params: Option<PathBuf>,
    /// Points of the GP timing problem.
    #[arg(long, default_value_t = 500)]
    pub(crate) gp_n: usize,
    /// Noise settings to measure: the configured sensors, domain variety (each walk its own
    /// Leddar mounting and noise model, `[variety]` ranges), or both.
    #[arg(long, value_enum, default_value_t = Noise::Both)]
    pub(crate) noise: Noise,
    /// Leave the echoes' amplitudes out of the per-return noise model (distances only, as
    /// for a recording without a01..a16).
    #[arg(long)]
    pub(crate) no_amplitudes: bool,
    /// Write the results as JSON here too.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
}

/// Which noise settings `bench igpr` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Noise {
    /// The configured sensors (domain variety off).
    Default,
    /// Domain variety on: every walk draws its own Leddar mounting and noise model.
    Variety,
    /// Both, one row each.
    Both,
}

/// The accuracy of the features under one noise setting.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct NoiseRow {
    /// `default` or `variety`.
    pub(crate) noise: &'static str,
    /// Frames with a true drop ≥ 5 cm whose edge lies inside the beams' footprint.
    pub(crate) step_frames: usize,
    /// Of those, frames where a step was detected.
    pub(crate) step_detected: usize,
    /// `step_detected / step_frames`.
    pub(crate) detection_rate: Option<f64>,
    /// Step frames with at least one real echo from beyond the edge.
    pub(crate) seen_step_frames: usize,
    /// Fraction of those with a detected step.
    pub(crate) seen_detection_rate: Option<f64>,
    /// Median |estimated − true| step height over detected step frames, metres.
    pub(crate) median_step_height_error_m: Option<f64>,
    /// Median |estimated − true| step distance over detected step frames, metres.
    pub(crate) median_step_distance_error_m: Option<f64>,
    /// Edge-free frames (no edge, wall or obstacle in view) on which a step was reported.
    pub(crate) false_step_frames: usize,
    /// Edge-free frames.
    pub(crate) flat_frames: usize,
    /// `false_step_frames / flat_frames`.
    pub(crate) false_step_rate: Option<f64>,
    /// Spurious returns (simulator truth) among returns of fitted frames.
    pub(crate) spurious_returns: usize,
    /// Fraction of them classified as outliers by iGPR.
    pub(crate) outlier_recall: Option<f64>,
    /// Spurious returns more than 3 cm off the true ground (visibly off the profile).
    pub(crate) spurious_returns_off_ground: usize,
    /// Outlier recall over those.
    pub(crate) outlier_recall_off_ground: Option<f64>,
    /// Bare-pavement returns wrongly called outliers.
    pub(crate) pavement_false_outlier_rate: Option<f64>,
    /// Frames whose features were (partly) undefined.
    pub(crate) undefined_frames: usize,
}

/// What `bench igpr` measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct BenchIgprResult {
    /// Frames evaluated per noise setting.
    pub(crate) frames: u64,
    /// Whether the echoes' amplitudes fed the per-return noise model.
    pub(crate) amplitudes: bool,
    /// One row per noise setting.
    pub(crate) rows: Vec<NoiseRow>,
    /// Mean µs per frame of feature extraction (fixed θ, one thread, default noise).
    pub(crate) us_per_frame: f64,
    /// GP problem size.
    pub(crate) gp_n: usize,
    /// Median ms of fit (Cholesky) + predict mean and std at N test points, fixed θ.
    pub(crate) gp_fit_predict_ms: f64,
    /// Median ms of one log marginal likelihood + gradient evaluation.
    pub(crate) gp_lml_grad_ms: f64,
    /// ms of a full hyper-parameter learning (BFGS, 3 restarts).
    pub(crate) gp_learn_ms: f64,
    /// Log marginal likelihood + gradient evaluations of that learning (all starts).
    pub(crate) gp_learn_evaluations: u64,
    /// ns per 16 × 16 kernel factorisation with faer (in place, no allocation).
    pub(crate) chol16_faer_ns: f64,
    /// ns per 16 × 16 kernel factorisation with a textbook loop.
    pub(crate) chol16_plain_ns: f64,
}

fn pseudo_noise(i: usize) -> f64 {
    // Same deterministic noise as bench/gp_fixtures.py and bench/gp_bench.py.
    let k = (i + 1) as f64;
    (12.9898 * k).sin() * 0.7 + (78.233 * k * 0.37).sin() * 0.3
}

/// The N-point timing problem shared with bench/gp_bench.py: x = 10 i / N,
/// y = sin x + 0.1 noise, θ = (1, 1, 0.1), test points offset by half a step.
pub(crate) fn gp_problem(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let x: Vec<f64> = (0..n).map(|i| 10.0 * i as f64 / n as f64).collect();
    let y = x
        .iter()
        .enumerate()
        .map(|(i, v)| v.sin() + 0.1 * pseudo_noise(i))
        .collect();
    let xs = (0..n).map(|i| 10.0 * (i as f64 + 0.5) / n as f64).collect();
    (x, y, xs)
}

/// The simulator's truth of one frame, as the scorer reads it.
fn truth_of(t: &curb_sim::FrameTruth) -> FrameTruth {
    let lt = &t.leddar;
    let mut out = FrameTruth {
        step_height_m: f64::from(t.step_height_m),
        step_distance_m: t.step_distance_m.map(f64::from),
        wall_distance_m: t.wall_distance_m.map(f64::from),
        ..FrameTruth::default()
    };
    for (c, ch) in out.channels.iter_mut().enumerate() {
        *ch = ChannelTruth {
            spurious: lt.spurious[c],
            true_range_m: f64::from(lt.true_range_m[c]),
            depression_deg: f64::from(lt.depression_deg[c]),
            pavement: lt.surface[c] == curb_sim::Surface::Pavement && !lt.litter[c],
            beyond_edge: !lt.no_echo[c]
                && matches!(
                    lt.surface[c],
                    curb_sim::Surface::Road | curb_sim::Surface::LowerPavement
                ),
            obstacle: !lt.no_echo[c]
                && !lt.spurious[c]
                && lt.surface[c] != curb_sim::Surface::Sky
                && !lt.surface[c].is_ground(),
        };
    }
    out
}

fn time_ms<T>(reps: usize, mut f: impl FnMut() -> anyhow::Result<T>) -> anyhow::Result<f64> {
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        std::hint::black_box(f()?);
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(&t))
}

/// Score the features on `frames` frames of `cfg` (each walk with its own Leddar geometry).
fn score_setting(
    cfg: &curb_sim::SimConfig,
    args: &Args,
    params: &LeddarParams,
    name: &'static str,
) -> anyhow::Result<NoiseRow> {
    let sim = Simulator::new(cfg.clone()).map_err(sim_error)?;
    let mut scorer = Scorer::new(&cfg.leddar.geometry());
    let mut scratch = curb_sim::Scratch::default();
    let mut pixels = Vec::new();
    let mut walk: Option<(u64, FeatureExtractor)> = None;
    for i in 0..args.frames {
        let f = sim.frame_parts(args.seed, i, false, &mut scratch, &mut pixels);
        let session = f.place.session;
        if walk.as_ref().is_none_or(|(s, _)| *s != session) {
            let g = sim.leddar_geometry(args.seed, session);
            scorer.set_geometry(&g);
            walk = Some((session, FeatureExtractor::new(&g, params.clone())?));
        }
        let Some((_, ex)) = &walk else { continue };
        let amps = (!args.no_amplitudes).then_some(&f.leddar.amplitudes);
        let a = ex.analyse_with_amplitudes(&f.leddar.distances, amps)?;
        scorer.add(&a, &f.leddar.distances, &truth_of(&f.truth));
    }
    let acc = scorer.finish();
    Ok(NoiseRow {
        noise: name,
        step_frames: acc.step_frames,
        step_detected: acc.step_detected,
        detection_rate: acc.detection_rate(),
        seen_step_frames: acc.seen_step_frames,
        seen_detection_rate: acc.seen_detection_rate(),
        median_step_height_error_m: acc.median_step_height_error_m,
        median_step_distance_error_m: acc.median_step_distance_error_m,
        false_step_frames: acc.false_step_frames,
        flat_frames: acc.flat_frames,
        false_step_rate: curb_igpr::score::ratio(acc.false_step_frames, acc.flat_frames),
        spurious_returns: acc.spurious_returns,
        outlier_recall: acc.outlier_recall(),
        spurious_returns_off_ground: acc.spurious_returns_off_ground,
        outlier_recall_off_ground: acc.outlier_recall_off_ground(),
        pavement_false_outlier_rate: acc.pavement_false_outlier_rate(),
        undefined_frames: acc.undefined_frames,
    })
}

/// Run the benchmark; prints a summary and returns the numbers.
pub(crate) fn bench_igpr(args: &Args) -> anyhow::Result<BenchIgprResult> {
    let mut cfg = load_config(args.config.as_deref())?;
    cfg.leddar.spurious_probability = args.spurious;
    let params = match &args.params {
        Some(p) => read_params(p)?,
        None => LeddarParams::default(),
    };
    let mut fixed_cfg = cfg.clone();
    fixed_cfg.variety.enabled = false;
    let mut varied_cfg = cfg;
    varied_cfg.variety.enabled = true;

    // Timing: features only, one thread, default noise, best of 3 passes.
    let sim = Simulator::new(fixed_cfg.clone()).map_err(sim_error)?;
    let ex = FeatureExtractor::new(&fixed_cfg.leddar.geometry(), params.clone())?;
    let mut scratch = curb_sim::Scratch::default();
    let mut pixels = Vec::new();
    let frames: Vec<_> = (0..args.frames)
        .map(|i| {
            sim.frame_parts(args.seed, i, false, &mut scratch, &mut pixels)
                .leddar
        })
        .collect();
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t0 = Instant::now();
        for f in &frames {
            let amps = (!args.no_amplitudes).then_some(&f.amplitudes);
            std::hint::black_box(ex.analyse_with_amplitudes(&f.distances, amps)?.features);
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let us_per_frame = 1e6 * best / frames.len().max(1) as f64;
    drop(frames);

    let mut rows = Vec::new();
    if args.noise != Noise::Variety {
        rows.push(score_setting(&fixed_cfg, args, &params, "default")?);
    }
    if args.noise != Noise::Default {
        rows.push(score_setting(&varied_cfg, args, &params, "variety")?);
    }

    // GP timings on the shared N-point problem.
    let (x, y, xs) = gp_problem(args.gp_n);
    let theta = Theta::new(1.0, 1.0, 0.1);
    let fixed = GpParams::new(theta).check()?;
    let gp_fit_predict_ms = time_ms(7, || {
        let fit = fixed.fit(&x, &y)?;
        Ok(fit.predict_noisy(&xs))
    })?;
    let gp_lml_grad_ms = time_ms(5, || {
        Ok(curb_igpr::log_marginal_likelihood(&x, &y, &theta, 0.0)?)
    })?;
    let learn = GpParams::new(theta).learn(true).restarts(3).check()?;
    let mut gp_learn_evaluations = 0;
    let gp_learn_ms = time_ms(1, || {
        let fit = learn.fit(&x, &y)?;
        gp_learn_evaluations = fit.optimisation().map_or(0, |r| r.evaluations);
        Ok(fit.log_marginal_likelihood())
    })?;

    let (chol16_faer_ns, chol16_plain_ns) = curb_igpr::gp::bench_small_cholesky(16, 9);

    let r = BenchIgprResult {
        frames: args.frames,
        amplitudes: !args.no_amplitudes,
        rows,
        us_per_frame,
        gp_n: args.gp_n,
        gp_fit_predict_ms,
        gp_lml_grad_ms,
        gp_learn_ms,
        gp_learn_evaluations,
        chol16_faer_ns,
        chol16_plain_ns,
    };
    let cm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1} cm", 100.0 * v));
    let pc = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1} %", 100.0 * v));
    outln!(
        "bench igpr: {} simulated frames per noise setting (seed {}; spurious p {} with the default noise, drawn per walk with variety; amplitudes {})",
        r.frames,
        args.seed,
        args.spurious,
        if r.amplitudes { "used" } else { "not used" }
    )?;
    outln!(
        "  {:<8} {:>6} {:>15} {:>15} {:>8} {:>8} {:>20} {:>16} {:>9} {:>10}",
        "noise",
        "steps",
        "detected",
        "of seen",
        "|dh|",
        "|dd|",
        "false steps",
        "outlier recall",
        "> 3 cm",
        "pave f.o."
    )?;
    for w in &r.rows {
        outln!(
            "  {:<8} {:>6} {:>15} {:>15} {:>8} {:>8} {:>20} {:>16} {:>9} {:>10}",
            w.noise,
            w.step_frames,
            format!("{} ({})", w.step_detected, pc(w.detection_rate)),
            format!("{} of {}", pc(w.seen_detection_rate), w.seen_step_frames),
            cm(w.median_step_height_error_m),
            cm(w.median_step_distance_error_m),
            format!(
                "{} of {} ({})",
                w.false_step_frames,
                w.flat_frames,
                pc(w.false_step_rate)
            ),
            format!("{} of {}", pc(w.outlier_recall), w.spurious_returns),
            pc(w.outlier_recall_off_ground),
            pc(w.pavement_false_outlier_rate)
        )?;
    }
    outln!(
        "  (steps: true drops >= 5 cm in view; seen: with an echo from beyond the edge; outlier recall over all spurious returns, then over those > 3 cm off the ground; goals: |dh| <= 1.5 cm, |dd| <= 10 cm median, false steps <= 5 % of edge-free frames, outlier recall >= 95 %)"
    )?;
    let undefined: Vec<String> = r
        .rows
        .iter()
        .map(|w| format!("{} {}", w.noise, w.undefined_frames))
        .collect();
    outln!(
        "  features: {:.2} us/frame (goal <= 50 us); undefined frames: {}",
        r.us_per_frame,
        undefined.join(", ")
    )?;
    outln!(
        "  GP N={}: fit+predict(mean,std) {:.2} ms; lml+grad {:.2} ms; learn (BFGS, 3 restarts) {:.1} ms ({} lml+grad evaluations)",
        r.gp_n,
        r.gp_fit_predict_ms,
        r.gp_lml_grad_ms,
        r.gp_learn_ms,
        r.gp_learn_evaluations
    )?;
    outln!(
        "  16x16 kernel Cholesky: faer {:.0} ns, textbook loop {:.0} ns",
        r.chol16_faer_ns,
        r.chol16_plain_ns
    )?;
    Ok(r)
}

/// Run the command.
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let r = bench_igpr(&args)?;
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&r)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    Ok(())
}
