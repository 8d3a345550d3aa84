//! `curbfuse train` / `compare` end to end on a tiny simulated dataset and a tiny network.
#![cfg(feature = "train")]
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::util::{
    TINY, curbfuse, curbfuse_exits, curbfuse_fails, curbfuse_ok, read, read_json, simulated,
    tempdir, tiny_config, val_json, write,
};

/// A simulated dataset of `frames` frames in `dir/data`, and the tiny config in `dir/tiny.toml`.
fn setup(dir: &Path, frames: u32) -> (PathBuf, PathBuf) {
    (simulated(dir, frames, 3), tiny_config(dir))
}

fn train_args<'a>(data: &'a str, cfg: &'a str, name: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--config",
        cfg,
        "--data",
        data,
        "--name",
        name,
        "--no-export",
    ]
}

/// results.csv without the wall-time column (the only column allowed to differ between runs).
fn results_without_time(run: &Path) -> Vec<String> {
    read(&run.join("results.csv"))
        .lines()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            if c.len() > 1 {
                c.remove(1);
            }
            c.join(",")
        })
        .collect()
}

/// The weights of a checkpoint, compared through what they compute: the bit patterns of the
/// logits of a fixed pseudo-random batch, plus the epoch recorded. (Raw checkpoint bytes carry
/// burn's per-process random parameter ids, so they differ between identical runs.)
fn sections(path: &Path) -> (Vec<u32>, u64) {
    let trained =
        curb_model::Trained::load(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let batch = curb_data::loader::Batch::synthetic(3, 1);
    let logits = trained
        .try_logits(&batch.images, &batch.leddar, batch.n)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let bits = logits.iter().flatten().map(|v| v.to_bits()).collect();
    (bits, trained.header.progress.epoch as u64)
}

#[test]
fn tiny_model_trains_and_loss_falls() {
    let tmp = tempdir();
    let (data, cfg) = setup(tmp.path(), 48);
    let (d, c) = (data.display().to_string(), cfg.display().to_string());
    let out = curbfuse_ok(tmp.path(), &train_args(&d, &c, "t"));
    assert!(out.contains("best epoch"), "{out}");
    let run = tmp.path().join("runs/train/t");
    for f in [
        "config.toml",
        "results.csv",
        "results.png",
        "confusion_matrix.png",
        "val_errors.png",
        "metrics.json",
        "weights/last.ckpt",
        "weights/best.ckpt",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    // Camera frames were decoded once into curb-data's frame cache beside the runs.
    let cached = std::fs::read_dir(tmp.path().join("runs/cache"))
        .map(|d| d.filter_map(|e| e.ok()).count())
        .unwrap_or(0);
    assert_eq!(cached, 1, "one frame cache file under runs/cache");
    let csv = read(&run.join("results.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 4, "{csv}");
    assert!(lines[0].starts_with("epoch,time_s,stage,train_loss"));
    let loss = |l: &str| l.split(',').nth(3).and_then(|v| v.parse::<f64>().ok());
    let (first, last) = (loss(lines[1]), loss(lines[3]));
    assert!(
        matches!((first, last), (Some(a), Some(b)) if b < a),
        "train loss did not fall: {csv}"
    );
    let m = read_json(&run.join("metrics.json"));
    for k in ["epoch", "n", "accuracy", "classes", "confusion"] {
        assert!(m.get(k).is_some(), "metrics.json lacks {k}: {m}");
    }
    // The resolved config is loadable as a config again.
    let again = curbfuse_ok(
        tmp.path(),
        &[
            "train",
            "--config",
            &run.join("config.toml").display().to_string(),
            "--epochs",
            "1",
            "--name",
            "t",
            "--no-export",
        ],
    );
    assert!(
        again.contains("runs/train/t2"),
        "a second run goes to t2: {again}"
    );
}

#[test]
fn without_data_the_builtin_default_is_simulated_at_the_configured_frame_interval() {
    let tmp = tempdir();
    let cfg = tmp.path().join("sparse.toml");
    write(
        &cfg,
        TINY.replace(
            "[data]\n",
            "[data]\nframes = 40\nsim_frame_interval_ms = 500\n",
        ),
    );
    let c = cfg.display().to_string();
    let args = [
        "train",
        "--config",
        &c,
        "--epochs",
        "1",
        "--name",
        "s",
        "--no-export",
    ];
    let stderr = |o: std::process::Output| String::from_utf8_lossy(&o.stderr).into_owned();
    let first = stderr(curbfuse_exits(tmp.path(), &args, 0));
    assert!(first.contains("simulating"), "{first}");
    let ds = tmp.path().join(format!(
        "runs/datasets/default-40-0-500ms-sim{}",
        curb_sim::SIM_VERSION
    ));
    let sim = read(&ds.join("simulate.toml"));
    assert!(sim.contains("frame_interval_ms = 500"), "{sim}");
    assert!(
        sim.contains(&format!("sim_version = {}", curb_sim::SIM_VERSION)),
        "{sim}"
    );
    // Frames are 500 ms apart within a walk.
    let cam = read(&ds.join("camera.csv"));
    let header: Vec<&str> = cam.lines().next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let ts = col("timestamp_ms").expect("camera.csv has a timestamp_ms column");
    let sess = col("session").expect("camera.csv has a session column");
    let rows: Vec<Vec<&str>> = cam
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let gap = rows
        .windows(2)
        .find(|w| w[0][sess] == w[1][sess])
        .map(|w| w[1][ts].parse::<i64>().unwrap_or(0) - w[0][ts].parse::<i64>().unwrap_or(0));
    assert_eq!(gap, Some(500), "{cam}");
    // The run reuses the dataset the second time.
    let again = stderr(curbfuse_exits(tmp.path(), &args, 0));
    assert!(!again.contains("simulating"), "{again}");
}

#[test]
fn simulated_frames_mixed_into_a_directory_join_train_and_val_stays_its_own() {
    let tmp = tempdir();
    let data = simulated(tmp.path(), 40, 5);
    let d = data.display().to_string();
    let stderr = |o: std::process::Output| String::from_utf8_lossy(&o.stderr).into_owned();
    let run = |name: &str, mix: &str| {
        let cfg = tmp.path().join(format!("{name}.toml"));
        write(&cfg, TINY.replace("sim_mix = 0", mix));
        let c = cfg.display().to_string();
        let args = [
            "train", "--config", &c, "--data", &d, "--epochs", "1", "--name", name,
        ];
        stderr(curbfuse_exits(tmp.path(), &args, 0))
    };
    let split_line = |err: &str| {
        err.lines()
            .find(|l| l.starts_with("data: "))
            .map(|l| l.split(';').next().unwrap_or("").to_string())
    };
    let alone = run("alone", "sim_mix = 0");
    assert!(!alone.contains("simulated frames"), "{alone}");
    // More simulated frames than the dataset has: their frame indices lie beyond its own.
    let mixed = run("mixed", "sim_mix = 60\nsim_mix_seed = 4");
    assert!(
        mixed.contains("simulating the frames mixed into the train split"),
        "{mixed}"
    );
    assert!(
        mixed.contains("train also has 60 simulated frames"),
        "{mixed}"
    );
    assert_eq!(
        split_line(&mixed),
        split_line(&alone),
        "the dataset's own split is unchanged"
    );
    let sim = tmp.path().join(format!(
        "runs/datasets/default-60-4-500ms-variety-sim{}",
        curb_sim::SIM_VERSION
    ));
    assert!(
        read(&sim.join("simulate.toml")).contains("enabled = true"),
        "the variety switch"
    );
    // `val` recognizes the run's own dataset and evaluates its val split, as training did.
    let best = tmp.path().join("runs/train/mixed/weights/best");
    let (j, _) = val_json(tmp.path(), &best.display().to_string(), &d, &[]);
    let trained = read_json(&tmp.path().join("runs/train/mixed/metrics.json"));
    assert_eq!(j["selection"]["own_dataset"], true, "{j}");
    assert_eq!(j["n"], trained["n"], "{j}\n{trained}");
    assert_eq!(j["accuracy"], trained["accuracy"], "{j}\n{trained}");
    // The simulated frames are made once, and are the pool that each epoch's draw comes from.
    let again = run(
        "again",
        "sim_mix = 60\nsim_mix_seed = 4\nsim_mix_per_epoch = 20",
    );
    assert!(!again.contains("simulating"), "{again}");
    assert!(
        again.contains("train also has 60 simulated frames (")
            && again.contains("), 20 of them drawn each epoch"),
        "{again}"
    );
}

/// Train `cfg` (4 epochs on `data`) twice uninterrupted and once killed after its first epoch
/// and resumed; all three must end with the same results.csv and the same `last` and `best`
/// weights. Returns the runs directory; the resumed run is `<tag>cut`.
fn check_resume(dir: &Path, data: &str, cfg_text: &str, tag: &str) -> PathBuf {
    let cfg = dir.join(format!("{tag}four.toml"));
    write(&cfg, cfg_text);
    let f = cfg.display().to_string();
    let (full, again, cut_name) = (
        format!("{tag}full"),
        format!("{tag}again"),
        format!("{tag}cut"),
    );
    curbfuse_ok(dir, &train_args(data, &f, &full));
    // Same seed, same machine: identical results (but the time column) and weights.
    curbfuse_ok(dir, &train_args(data, &f, &again));
    let runs = dir.join("runs/train");
    assert_eq!(
        results_without_time(&runs.join(&full)),
        results_without_time(&runs.join(&again))
    );
    assert_eq!(
        sections(&runs.join(&full).join("weights/last.ckpt")),
        sections(&runs.join(&again).join("weights/last.ckpt"))
    );

    // Kill a run once its first epoch is reported, then resume it.
    let mut child = Command::new(env!("CARGO_BIN_EXE_curbfuse"))
        .args(train_args(data, &f, &cut_name))
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn curbfuse train");
    if let Some(err) = child.stderr.take() {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if line.starts_with("epoch   1") {
                break;
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    let cut = runs.join(&cut_name);
    assert!(cut.join("weights/last.ckpt").is_file());
    let rows_before = read(&cut.join("results.csv")).lines().count();
    assert!(rows_before < 5, "the kill came too late to test anything");
    let resumed_from = sections(&cut.join("weights/last.ckpt")).1 as usize;
    // Resumed with its own config but for a save period, which is not part of the recipe.
    let keep = dir.join(format!("{tag}keep.toml"));
    let stored = read(&cut.join("config.toml"));
    assert!(stored.contains("\nsave_period = 0\n"), "{stored}");
    write(
        &keep,
        stored.replacen("\nsave_period = 0\n", "\nsave_period = 1\n", 1),
    );
    curbfuse_ok(
        dir,
        &[
            "train",
            "--resume",
            "--name",
            &cut_name,
            "--config",
            &keep.display().to_string(),
            "--no-export",
        ],
    );
    assert_eq!(
        results_without_time(&runs.join(&full)),
        results_without_time(&cut)
    );
    for e in 1..=4 {
        let kept = cut.join(format!("weights/epoch{e}.ckpt"));
        // Epochs trained before the kill were not kept; every resumed one is.
        assert_eq!(kept.is_file(), e > resumed_from, "{}", kept.display());
    }
    assert_eq!(
        sections(&runs.join(&full).join("weights/last.ckpt")),
        sections(&cut.join("weights/last.ckpt")),
        "resumed weights differ from the uninterrupted run's"
    );
    assert_eq!(
        sections(&runs.join(&full).join("weights/best.ckpt")).0,
        sections(&cut.join("weights/best.ckpt")).0
    );
    runs
}

#[test]
fn a_resume_whose_config_means_other_preprocessing_is_refused_naming_the_key() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 40, 3).display().to_string();
    let one = TINY.replace("epochs = 3", "epochs = 1");
    let ranges = dir.join("ranges.toml");
    write(
        &ranges,
        format!("{one}\n[preprocess.leddar]\ninput = \"ranges\"\n"),
    );
    curbfuse_ok(dir, &train_args(&data, &ranges.display().to_string(), "r"));
    let stored = read(&dir.join("runs/train/r/config.toml"));
    assert!(stored.contains("input = \"ranges\""), "{stored}");
    // The same file without the line means the default ground profile, not what the weights
    // were trained on.
    let ground = dir.join("ground.toml");
    write(&ground, &one);
    let err = curbfuse_fails(
        dir,
        &[
            "train",
            "--resume",
            "--name",
            "r",
            "--config",
            &ground.display().to_string(),
            "--no-export",
        ],
        2,
    );
    assert!(
        err.contains("preprocess.leddar.input") && err.contains("ranges"),
        "{err}"
    );
}

#[test]
fn resume_after_a_kill_reproduces_the_uninterrupted_run() {
    let tmp = tempdir();
    let (data, _) = setup(tmp.path(), 48);
    let d = data.display().to_string();
    let runs = check_resume(
        tmp.path(),
        &d,
        &TINY.replace("epochs = 3", "epochs = 4"),
        "",
    );
    let cut = runs.join("cut");
    // Without a weight average, `model` is the optimizer's weights: no `train_model` section.
    let last = curb_model::checkpoint::Checkpoint::read(&runs.join("full/weights/last.ckpt"));
    assert!(
        last.is_ok_and(|c| c.section("optimizer").is_some() && c.section("train_model").is_none())
    );

    // Resuming with a different config names what differs.
    let other = tmp.path().join("other.toml");
    write(&other, TINY.replace("lr = 0.003", "lr = 0.01"));
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "train",
            "--resume",
            "--name",
            "cut",
            "--config",
            &other.display().to_string(),
            "--no-export",
        ],
        2,
    );
    assert!(err.contains("train.lr"), "{err}");
    // A corrupt checkpoint is refused, not half-loaded.
    write(&cut.join("weights/last.ckpt"), "not a checkpoint");
    let err = curbfuse_fails(
        tmp.path(),
        &["train", "--resume", "--name", "cut", "--no-export"],
        2,
    );
    assert!(err.contains("last.ckpt"), "{err}");
}

#[test]
fn a_weight_average_is_validated_kept_and_resumed() {
    let tmp = tempdir();
    let (data, _) = setup(tmp.path(), 48);
    let d = data.display().to_string();
    let cfg = TINY
        .replace("epochs = 3", "epochs = 4")
        .replace("ema_decay = 0.0", "ema_decay = 0.9\nema_tau = 3.0");
    let runs = check_resume(tmp.path(), &d, &cfg, "ema");
    // `last` holds the average (evaluated, exported) and the optimizer's weights apart.
    let last = runs.join("emafull/weights/last.ckpt");
    let batch = curb_data::loader::Batch::synthetic(3, 1);
    let logits = |section: &str| {
        let device = curb_model::default_device();
        curb_model::Trained::load_section(&last, section, &device)
            .and_then(|t| t.try_logits(&batch.images, &batch.leddar, batch.n))
            .unwrap_or_else(|e| panic!("{}: {e}", last.display()))
    };
    assert_ne!(
        logits("model"),
        logits("train_model"),
        "the average equals the trained weights"
    );
}

#[test]
fn branch_dropout_trains_other_weights_and_resumes_exactly() {
    let tmp = tempdir();
    let (data, _) = setup(tmp.path(), 48);
    let d = data.display().to_string();
    let four = TINY.replace("epochs = 3", "epochs = 4");
    let cfg = four.replace("seed = 7", "seed = 7\nbranch_dropout = 0.3");
    // The dropout draws come from (seed, epoch): a killed run resumes to the same weights.
    let runs = check_resume(tmp.path(), &d, &cfg, "bd");
    let plain = tmp.path().join("plain.toml");
    write(&plain, &four);
    curbfuse_ok(
        tmp.path(),
        &train_args(&d, &plain.display().to_string(), "plain"),
    );
    assert_ne!(
        sections(&runs.join("bdfull/weights/last.ckpt")).0,
        sections(&runs.join("plain/weights/last.ckpt")).0,
        "branch dropout left the training unchanged"
    );
}

/// The results.csv rows of a run as (epoch, val loss, val accuracy).
fn val_rows(run: &Path) -> Vec<(usize, f64, f64)> {
    let csv = read(&run.join("results.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("results.csv has no {name}: {csv}"))
    };
    let (ie, il, ia) = (col("epoch"), col("val_loss"), col("val_acc"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let num = |i: usize| c[i].parse::<f64>().unwrap_or_else(|e| panic!("{l}: {e}"));
            (num(ie) as usize, num(il), num(ia))
        })
        .collect()
}

#[test]
fn the_best_epoch_follows_the_monitor_and_every_nth_epoch_is_kept() {
    let tmp = tempdir();
    let data = simulated(tmp.path(), 96, 3).display().to_string();
    // A rate and inputs at which the tiny net's val loss and val accuracy disagree on the
    // best epoch.
    let recipe = format!(
        "{}\n[preprocess.image]\nper_frame = false\n\n[preprocess.leddar]\ninput = \"ranges\"\n\n\
         [augment]\ngamma = 0.0\n",
        TINY.replace("epochs = 3", "epochs = 6")
            .replace("lr = 0.003", "lr = 0.01")
    );
    let mut best = Vec::new();
    for (name, monitor, label) in [
        ("loss", "val_loss", "val loss"),
        ("acc", "val_accuracy", "val accuracy"),
        ("last", "last", ""),
    ] {
        let cfg = tmp.path().join(format!("{name}.toml"));
        let text = recipe.replace(
            "epochs = 6",
            &format!("epochs = 6\nmonitor = \"{monitor}\"\nsave_period = 2"),
        );
        write(&cfg, &text);
        let out = curbfuse_ok(
            tmp.path(),
            &train_args(&data, &cfg.display().to_string(), name),
        );
        let run = tmp.path().join("runs/train").join(name);
        let rows = val_rows(&run);
        assert_eq!(rows.len(), 6, "{rows:?}");
        // Lowest loss; or highest accuracy, ties to the lower loss; then the earlier epoch; or
        // the last epoch.
        let mut expected = rows[0];
        for r in &rows[1..] {
            let better = match name {
                "loss" => r.1 < expected.1,
                "last" => true,
                _ => r.2 > expected.2 || (r.2 == expected.2 && r.1 < expected.1),
            };
            if better {
                expected = *r;
            }
        }
        let said = match name {
            "last" => format!("kept epoch {}, the last", expected.0),
            _ => format!("best epoch {} by {label}", expected.0),
        };
        assert!(out.contains(&said), "expected {said:?} of {rows:?}: {out}");
        let weights = run.join("weights");
        let kept = sections(&weights.join("best.ckpt"));
        assert_eq!(kept.1, expected.0 as u64, "{name}: {rows:?}");
        // Every second epoch's weights are kept, each as it was validated.
        for e in 1..=6 {
            let path = weights.join(format!("epoch{e}.ckpt"));
            assert_eq!(path.exists(), e % 2 == 0, "{}", path.display());
            if e % 2 == 0 {
                let epoch = sections(&path);
                assert_eq!(epoch.1, e as u64);
                if e == expected.0 {
                    assert_eq!(epoch.0, kept.0, "epoch {e} is the best: the same weights");
                }
            }
        }
        assert_eq!(
            sections(&weights.join("epoch6.ckpt")).0,
            sections(&weights.join("last.ckpt")).0,
            "the last epoch's kept weights are `last`'s"
        );
        best.push((expected.0, rows));
    }
    // The monitor chooses among the same epochs: it does not change the training.
    assert_eq!(best[0].1, best[1].1, "the runs trained alike");
    assert_eq!(best[0].1, best[2].1, "the runs trained alike");
    assert_ne!(
        best[0].0, best[1].0,
        "the loss and accuracy monitors disagree here"
    );

    // `val` takes a kept epoch like any checkpoint and scores it as training validated it.
    let json = tmp.path().join("epoch2.json");
    curbfuse_ok(
        tmp.path(),
        &[
            "val",
            "--model",
            &tmp.path()
                .join("runs/train/acc/weights/epoch2")
                .display()
                .to_string(),
            "--data",
            &data,
            "--json",
            &json.display().to_string(),
        ],
    );
    let acc = read_json(&json)["accuracy"].as_f64();
    let trained = best[1].1[1].2;
    assert!(
        acc.is_some_and(|a| (a - trained).abs() < 1e-6),
        "val of epoch 2: {acc:?}, training: {trained}"
    );
}

#[test]
fn config_errors_exit_2_naming_the_key() {
    let tmp = tempdir();
    for (text, key) in [
        ("[train]\nlrr = 0.1\n", "train.lrr"),
        ("[train]\nlr = \"fast\"\n", "train.lr"),
        ("[train]\nlr = 7.0\n", "train.lr"),
        ("[train]\nbatch_size = 0\n", "train.batch_size"),
        ("[model]\nconv_channels = []\n", "model.conv_channels"),
        ("[model]\nbranches = \"radar\"\n", "model.branches"),
        ("[data]\nval_fraction = 1.5\n", "data.val_fraction"),
        ("[data]\nsim_mix = 5\n", "data.sim_mix"),
        ("[data]\nsim_mix_per_epoch = 5\n", "data.sim_mix_per_epoch"),
        ("[train]\nbranch_dropout = 0.7\n", "train.branch_dropout"),
        ("[nope]\nx = 1\n", "nope"),
    ] {
        let p = tmp.path().join("bad.toml");
        write(&p, text);
        let err = curbfuse_fails(
            tmp.path(),
            &["train", "--config", &p.display().to_string()],
            2,
        );
        // The file, the line of the key and the key: a typo, a wrong type or a range.
        let line = if key == "nope" { 1 } else { 2 };
        let want = format!("bad.toml:{line}: key `{key}`");
        assert!(err.contains(&want), "{text:?}: expected `{want}` in: {err}");
    }
    let err = curbfuse_fails(tmp.path(), &["train", "--branches", "radar"], 2);
    assert!(err.contains("radar"), "{err}");
    let err = curbfuse_fails(tmp.path(), &["train", "--resume", "--name", "none"], 2);
    assert!(err.contains("last.ckpt"), "{err}");
    // A device: misspelt, or a GPU backend this build does not contain.
    let err = curbfuse_fails(tmp.path(), &["train", "--device", "gpu"], 2);
    assert!(err.contains("`gpu`") && err.contains("cuda:N"), "{err}");
    for (device, feature) in [("wgpu", "wgpu"), ("cuda:1", "cuda")] {
        let choice: curb_model::DeviceChoice = device.parse().unwrap();
        if choice.is_compiled_in() {
            continue;
        }
        let err = curbfuse_fails(tmp.path(), &["train", "--device", device], 2);
        assert!(
            err.contains("train.device") && err.contains(&format!("--features {feature}")),
            "{err}"
        );
        let p = tmp.path().join("device.toml");
        write(&p, format!("[train]\ndevice = \"{device}\"\n"));
        let err = curbfuse_fails(
            tmp.path(),
            &["train", "--config", &p.display().to_string()],
            2,
        );
        assert!(err.contains("train.device"), "{err}");
        let err = curbfuse_fails(
            tmp.path(),
            &["bench", "train", "--steps", "1", "--device", device],
            2,
        );
        assert!(err.contains(&format!("--features {feature}")), "{err}");
    }
}

#[test]
fn a_non_finite_loss_stops_with_a_clear_message() {
    let tmp = tempdir();
    let (data, _) = setup(tmp.path(), 24);
    let cfg = tmp.path().join("nan.toml");
    write(
        &cfg,
        format!("{TINY}\n[preprocess.image]\nper_frame = false\nmean = 0.0\nstd = 1e-45\n"),
    );
    let err = curbfuse_fails(
        tmp.path(),
        &train_args(&data.display().to_string(), &cfg.display().to_string(), "n"),
        1,
    );
    assert!(err.contains("loss became"), "{err}");
}

#[test]
fn compare_writes_one_row_per_model_and_the_igpr_baseline() {
    let tmp = tempdir();
    let (data, cfg) = setup(tmp.path(), 48);
    let out = curbfuse_ok(
        tmp.path(),
        &[
            "compare",
            "--data",
            &data.display().to_string(),
            "--config",
            &cfg.display().to_string(),
            "--epochs",
            "1",
            "--name",
            "c",
        ],
    );
    let dir = tmp.path().join("runs/compare/c");
    let csv = read(&dir.join("compare.csv"));
    let models: Vec<&str> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next())
        .collect();
    assert_eq!(
        models,
        ["camera", "leddar", "fusion", "igpr-baseline"],
        "{csv}"
    );
    for line in csv.lines().skip(1) {
        let acc: f64 = line.split(',').nth(2).expect(line).parse().expect(line);
        assert!((0.0..=1.0).contains(&acc), "{line}");
    }
    assert!(read(&dir.join("compare.md")).contains("| igpr-baseline |"));
    assert!(out.contains("igpr-baseline"), "{out}");

    // With simulated frames mixed in, the networks train on them too, but the iGPR baseline is
    // fitted on the dataset's own train frames and scores as before.
    let mixed = tmp.path().join("mixed.toml");
    write(&mixed, read(&cfg).replace("sim_mix = 0", "sim_mix = 60"));
    let out = curbfuse(
        tmp.path(),
        &[
            "compare",
            "--data",
            &data.display().to_string(),
            "--config",
            &mixed.display().to_string(),
            "--epochs",
            "1",
            "--name",
            "m",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("train also has 60 simulated frames"), "{err}");
    let baseline = |csv: &str| {
        csv.lines()
            .find(|l| l.starts_with("igpr-baseline,"))
            .map(str::to_string)
    };
    let m = read(&tmp.path().join("runs/compare/m/compare.csv"));
    assert!(baseline(&csv).is_some(), "{csv}");
    assert_eq!(baseline(&m), baseline(&csv), "{m}\n{csv}");
}
