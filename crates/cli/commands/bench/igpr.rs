//! `curbfuse bench igpr`: accuracy of the Leddar iGPR features on simulated frames (the
//! simulator knows the true step and which returns are spurious) and timings: µs per frame of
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
    /// config's `leddar.spurious_probability`, so enough outliers are injected to measure).
    #[arg(long, default_value_t = 0.03)]
    pub(crate) spurious: f64,
    /// iGPR/feature parameters (TOML, `LeddarParams`).
    #[arg(long)]
    pub(crate) params: Option<PathBuf>,
    /// Points of the GP timing problem.
    #[arg(long, default_value_t = 500)]
    pub(crate) gp_n: usize,
    /// Write the results as JSON here too.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
}

/// What `bench igpr` measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct BenchIgprResult {
    /// Frames evaluated.
    pub(crate) frames: u64,
    /// Frames with a true drop ≥ 5 cm whose edge lies inside the beams' footprint.
    pub(crate) step_frames: usize,
    /// Of those, frames where a step was detected.
    pub(crate) step_detected: usize,
    /// Median |estimated − true| step height over detected step frames, metres.
    pub(crate) median_step_height_error_m: Option<f64>,
    /// Median |estimated − true| step distance over detected step frames, metres.
    pub(crate) median_step_distance_error_m: Option<f64>,
    /// Frames without a true edge ahead in the footprint on which a step was reported.
    pub(crate) false_step_frames: usize,
    /// Frames without a true edge in the footprint.
    pub(crate) flat_frames: usize,
    /// Spurious returns (simulator truth) among returns of fitted frames.
    pub(crate) spurious_returns: usize,
    /// Fraction of them classified as outliers by iGPR.
    pub(crate) outlier_recall: Option<f64>,
    /// Spurious returns more than 3 cm off the true ground (visibly off the profile).
    pub(crate) spurious_returns_off_ground: usize,
    /// Outlier recall over those.
    pub(crate) outlier_recall_off_ground: Option<f64>,
    /// Pavement returns (ground truth pavement under the walker) wrongly called outliers.
    pub(crate) pavement_false_outlier_rate: Option<f64>,
    /// Frames whose features were (partly) undefined.
    pub(crate) undefined_frames: usize,
    /// Mean µs per frame of feature extraction (fixed θ, one thread).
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
            pavement: lt.surface[c] == curb_sim::Surface::Pavement,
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

/// Run the benchmark; prints a summary and returns the numbers.
pub(crate) fn bench_igpr(args: &Args) -> anyhow::Result<BenchIgprResult> {
    let mut cfg = load_config(args.config.as_deref())?;
    cfg.leddar.spurious_probability = args.spurious;
    let params = match &args.params {
        Some(p) => read_params(p)?,
        None => LeddarParams::default(),
    };
    let sim = Simulator::new(cfg.clone()).map_err(sim_error)?;
    let geom = cfg.leddar.geometry();
    let ex = FeatureExtractor::new(&geom, params)?;

    let mut frames = Vec::with_capacity(args.frames as usize);
    let mut scratch = curb_sim::Scratch::default();
    let mut pixels = Vec::new();
    for i in 0..args.frames {
        frames.push(sim.frame_parts(args.seed, i, false, &mut scratch, &mut pixels));
    }
    // Timing: features only, one thread, all frames, best of 3 passes.
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t0 = Instant::now();
        for f in &frames {
            std::hint::black_box(ex.features(&f.leddar.distances)?);
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let us_per_frame = 1e6 * best / frames.len().max(1) as f64;

    let mut scorer = Scorer::new(&geom);
    for f in &frames {
        let a = ex.analyse(&f.leddar.distances)?;
        scorer.add(&a, &f.leddar.distances, &truth_of(&f.truth));
    }
    let acc = scorer.finish();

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
        step_frames: acc.step_frames,
        step_detected: acc.step_detected,
        median_step_height_error_m: acc.median_step_height_error_m,
        median_step_distance_error_m: acc.median_step_distance_error_m,
        false_step_frames: acc.false_step_frames,
        flat_frames: acc.flat_frames,
        spurious_returns: acc.spurious_returns,
        outlier_recall: acc.outlier_recall(),
        spurious_returns_off_ground: acc.spurious_returns_off_ground,
        outlier_recall_off_ground: acc.outlier_recall_off_ground(),
        pavement_false_outlier_rate: acc.pavement_false_outlier_rate(),
        undefined_frames: acc.undefined_frames,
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
        "bench igpr: {} simulated frames (seed {}, spurious p {})",
        r.frames,
        args.seed,
        args.spurious
    )?;
    outln!(
        "  steps >= 5 cm in view: {} frames, detected {} ({}); median |dh| {} (goal <= 1.5 cm), median |dd| {} (goal <= 10 cm)",
        r.step_frames,
        r.step_detected,
        pc(acc.detection_rate()),
        cm(r.median_step_height_error_m),
        cm(r.median_step_distance_error_m)
    )?;
    outln!(
        "  false steps: {} of {} frames without an edge in view",
        r.false_step_frames,
        r.flat_frames
    )?;
    outln!(
        "  outlier recall on spurious returns: {} of {} (goal >= 95 %); > 3 cm off the ground: {} of {}; pavement false-outlier rate {}",
        pc(r.outlier_recall),
        r.spurious_returns,
        pc(r.outlier_recall_off_ground),
        r.spurious_returns_off_ground,
        pc(r.pavement_false_outlier_rate)
    )?;
    outln!(
        "  features: {:.2} us/frame (goal <= 50 us); undefined frames: {}",
        r.us_per_frame,
        r.undefined_frames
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
