//! `export` / `val` / `predict` / `bench onnx` end to end: a tiny model trained on a tiny
//! simulated dataset, exported to ONNX, evaluated under burn and under tract (same report),
//! predicted frame by frame, and refused when the file is not a contract model.
use std::path::{Path, PathBuf};

use crate::util::{curbfuse_fails, tempdir, write};
#[cfg(feature = "train")]
use crate::util::{curbfuse_ok, read, read_json, simulated, tiny_config};

/// Simulate 40 frames, train the tiny model 2 epochs for `branches`, export it. Returns
/// (dataset dir, weights path, onnx path).
#[cfg(feature = "train")]
fn trained_and_exported(dir: &Path, branches: &str) -> (PathBuf, PathBuf, PathBuf) {
    let data = simulated(dir, 40, 5);
    let d = data.display().to_string();
    let c = tiny_config(dir).display().to_string();
    curbfuse_ok(
        dir,
        &[
            "train",
            "--config",
            &c,
            "--data",
            &d,
            "--name",
            "t",
            "--epochs",
            "2",
            "--branches",
            branches,
            "--no-export",
        ],
    );
    let weights = dir.join("runs/train/t/weights/best");
    let onnx = dir.join("runs/train/t/best.onnx");
    let out = curbfuse_ok(
        dir,
        &["export", "--weights", &weights.display().to_string()],
    );
    assert!(out.contains("best.onnx"), "{out}");
    assert!(onnx.is_file(), "export wrote no best.onnx");
    (data, weights, onnx)
}

#[cfg(feature = "train")]
#[test]
fn val_gives_the_same_report_under_burn_and_tract() {
    let tmp = tempdir();
    let (data, weights, onnx) = trained_and_exported(tmp.path(), "fusion");
    let side = read_json(&tmp.path().join("runs/train/t/model.json"));
    assert_eq!(side["branches"], "fusion");
    assert_eq!(side["model_io_version"], 3);
    assert_eq!(side["decision_threshold"], 0.5);
    assert_eq!(side["run_id"], "t");

    let d = data.display().to_string();
    let (jb, jt) = (tmp.path().join("burn.json"), tmp.path().join("tract.json"));
    let w = weights.display().to_string();
    let o = onnx.display().to_string();
    let burn = curbfuse_ok(
        tmp.path(),
        &[
            "val",
            "--model",
            &w,
            "--data",
            &d,
            "--json",
            &jb.display().to_string(),
            "--policy",
            "2-of-3",
            "--split",
            "all",
        ],
    );
    let tract = curbfuse_ok(
        tmp.path(),
        &[
            "val",
            "--model",
            &o,
            "--data",
            &d,
            "--json",
            &jt.display().to_string(),
            "--policy",
            "2-of-3",
            "--split",
            "all",
            "--out",
            &tmp.path().join("plots").display().to_string(),
            "--predictions",
            &tmp.path().join("pred.csv").display().to_string(),
        ],
    );
    assert!(
        burn.contains("(burn,") && tract.contains("(tract,"),
        "{burn}\n{tract}"
    );
    let (b, t) = (read_json(&jb), read_json(&jt));
    assert_eq!(b, t, "burn and tract reports differ");
    assert!(t["n"].as_u64().is_some_and(|n| n > 0 && n <= 40), "{t}");
    assert!(t["policy"]["approaches"].as_u64().is_some(), "{t}");
    // The per-frame CSV counts to the report's confusion matrix [[tn, fp], [fn, tp]].
    let pred = read(&tmp.path().join("pred.csv"));
    let mut lines = pred.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let ti = col("truth").expect("pred.csv has a truth column");
    let pi = col("predicted").expect("pred.csv has a predicted column");
    assert!(col("scene").is_some(), "tags missing: {header:?}");
    let mut cm = [[0u64; 2]; 2];
    let mut rows = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let k = |v: &str| usize::from(v == "positive");
        cm[k(f[ti])][k(f[pi])] += 1;
        rows += 1;
    }
    assert_eq!(Some(rows), t["n"].as_u64(), "{pred}");
    assert_eq!(serde_json::json!(cm), t["confusion"], "{pred}");
    assert!(tmp.path().join("plots/confusion_matrix.png").is_file());
    assert!(tmp.path().join("plots/val_errors.png").is_file());
}

#[cfg(feature = "train")]
#[test]
fn predict_reports_every_frame_and_single_frames() {
    let tmp = tempdir();
    let (data, _, onnx) = trained_and_exported(tmp.path(), "leddar");
    let o = onnx.display().to_string();
    let out = curbfuse_ok(
        tmp.path(),
        &[
            "predict",
            "--model",
            &o,
            "--data",
            &data.display().to_string(),
            "--json",
        ],
    );
    let v: serde_json::Value = serde_json::from_str(&out).expect("predict --json prints JSON");
    let frames = v["frames"].as_array().map(Vec::len).unwrap_or(0);
    assert_eq!(frames, 40, "{out}");
    let f = &v["frames"][0];
    for k in [
        "image",
        "session",
        "timestamp_ms",
        "class",
        "p_positive",
        "logits",
        "latency_ms",
    ] {
        assert!(f.get(k).is_some(), "frame lacks {k}: {f}");
    }
    let p = f["p_positive"].as_f64().unwrap_or(-1.0);
    assert!((0.0..=1.0).contains(&p));

    let one = curbfuse_ok(
        tmp.path(),
        &[
            "predict",
            "--model",
            &o,
            "--leddar",
            "1.5,1.5,1.6,1.6,1.7,,1.8,1.9,2,2.1,2.2,2.4,2.6,-,3,3.5",
        ],
    );
    assert!(one.contains("p_positive") && one.contains(" ms"), "{one}");
    let err = curbfuse_fails(
        tmp.path(),
        &["predict", "--model", &o, "--leddar", "1,2,3"],
        2,
    );
    assert!(err.contains("16"), "{err}");
}

#[test]
fn predict_refuses_a_file_that_is_not_a_contract_model() {
    let tmp = tempdir();
    let bad = tmp.path().join("bad.onnx");
    write(&bad, b"not a protobuf at all");
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "predict",
            "--model",
            &bad.display().to_string(),
            "--leddar",
            "1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1",
        ],
        2,
    );
    assert!(err.contains("bad.onnx"), "{err}");
    let missing = tmp.path().join("missing.onnx");
    let err = curbfuse_fails(
        tmp.path(),
        &[
            "val",
            "--model",
            &missing.display().to_string(),
            "--data",
            ".",
        ],
        2,
    );
    assert!(err.contains("missing.onnx"), "{err}");
}
