//! Which frames `val` and `predict` evaluate (the run's own split settings on its own dataset,
//! every frame of another), and output into a closed pipe.
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

use crate::util::{curbfuse_ok, read_json as json, simulated, tempdir, val_json};

/// A tiny model whose run puts half of the sessions in val (the default is 0.3) with its own
/// seed, so that evaluating with the dataset defaults would pick other frames.
#[cfg(feature = "train")]
const TINY_HALF_VAL: &str = r#"
[model]
conv_channels = [4, 4, 4, 4, 4]
ann_widths = [8, 8]
head_widths = [16]

[data]
val_fraction = 0.5
sim_mix = 0

[train]
epochs = 1
min_steps = 0
batch_size = 8
lr = 0.003
threads = 2
seed = 3
"#;

/// Train the tiny half-val model on `data` as run `t` and export it.
#[cfg(feature = "train")]
fn train_half_val(dir: &Path, data: &str) {
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY_HALF_VAL).unwrap();
    curbfuse_ok(
        dir,
        &[
            "train",
            "--config",
            &cfg.display().to_string(),
            "--data",
            data,
            "--name",
            "t",
        ],
    );
}

#[cfg(feature = "train")]
#[test]
fn val_evaluates_the_runs_own_val_frames_and_all_frames_of_another_dataset() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 60, 5).display().to_string();
    train_half_val(dir, &data);
    let metrics = json(&dir.join("runs/train/t/metrics.json"));
    let val_n = metrics["n"].as_u64().unwrap();

    for model in ["runs/train/t/weights/best", "runs/train/t/best.onnx"] {
        let (v, out) = val_json(dir, model, &data, &[]);
        // The frames and the numbers of training's own validation of its best epoch.
        assert_eq!(v["n"].as_u64(), Some(val_n), "{model}: {out}");
        assert_eq!(v["confusion"], metrics["confusion"], "{model}: {out}");
        assert_eq!(v["accuracy"], metrics["accuracy"], "{model}: {out}");
        let sel = &v["selection"];
        assert_eq!(sel["split"], "val", "{sel}");
        assert_eq!(sel["own_dataset"], true, "{sel}");
        assert_eq!(sel["run_settings"], true, "{sel}");
        assert_eq!(sel["val_fraction"], 0.5, "{sel}");
        assert_eq!(sel["seed"], 3, "{sel}");
        assert_eq!(sel["frames"].as_u64(), Some(val_n), "{sel}");
        assert!(
            out.contains(&format!("evaluated: {val_n} frames of")) && out.contains("(val split)"),
            "{out}"
        );
    }

    // Another dataset: every frame, and the report says so.
    let other_dir = dir.join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let other = simulated(&other_dir, 30, 9).display().to_string();
    let (v, out) = val_json(dir, "runs/train/t/best.onnx", &other, &[]);
    let sel = &v["selection"];
    assert_eq!(sel["split"], "all", "{sel}");
    assert_eq!(sel["own_dataset"], false, "{sel}");
    assert_eq!(sel["frames"], sel["of"], "{sel}");
    assert_eq!(v["n"], sel["frames"], "{v}");
    assert!(v["n"].as_u64().is_some_and(|n| n >= 25), "{v}");
    assert!(out.contains("not trained on"), "{out}");

    // An explicit split on another dataset uses the run's fraction and seed.
    let out = curbfuse_ok(
        dir,
        &[
            "val",
            "--model",
            "runs/train/t/best.onnx",
            "--data",
            &other,
            "--split",
            "val",
        ],
    );
    assert!(
        out.contains("(val split)") && out.contains("val_fraction 0.5, seed 3"),
        "{out}"
    );
}

/// Run `curbfuse args`, read `keep` bytes of its stdout, close the pipe, and return its exit
/// code and stderr.
fn close_early(cwd: &Path, args: &[&str], keep: usize) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_curbfuse"))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut buf = vec![0u8; keep];
    stdout.read_exact(&mut buf).unwrap();
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn printing_into_a_closed_pipe_stops_quietly() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scans = dir.join("lidar").display().to_string();
    curbfuse_ok(
        dir,
        &[
            "lidar", "simulate", "--out", &scans, "--frames", "3", "--seed", "2",
        ],
    );
    // One line per scan: the reader is gone after the first.
    let out = dir.join("curbs").display().to_string();
    let (code, err) = close_early(
        dir,
        &["lidar", "detect", "--data", &scans, "--out", &out],
        4,
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[cfg(feature = "train")]
#[test]
fn predict_streams_into_a_closed_pipe_and_into_a_file() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 60, 5).display().to_string();
    train_half_val(dir, &data);
    let (code, err) = close_early(
        dir,
        &[
            "predict",
            "--model",
            "runs/train/t/best.onnx",
            "--data",
            &data,
            "--json",
        ],
        16,
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // `--json FILE` writes the same frames to a file.
    let file = dir.join("frames.json");
    let f = file.display().to_string();
    let out = curbfuse_ok(
        dir,
        &[
            "predict",
            "--model",
            "runs/train/t/best.onnx",
            "--data",
            &data,
            "--json",
            &f,
        ],
    );
    assert!(out.contains("frames written to"), "{out}");
    let v = json(&file);
    assert_eq!(v["frames"].as_array().map(Vec::len), Some(60), "{v}");

    // The device benchmark is `bench onnx`.
    let b = dir.join("bench.json");
    curbfuse_ok(
        dir,
        &[
            "bench",
            "onnx",
            "--model",
            "runs/train/t/best.onnx",
            "--json",
            &b.display().to_string(),
        ],
    );
    let v = json(&b);
    for k in ["batch1_median_ms", "batch32_fps", "threads"] {
        assert!(v[k].as_f64().is_some_and(|x| x > 0.0), "{k}: {v}");
    }
}
