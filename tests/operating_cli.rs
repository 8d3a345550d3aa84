//! The decision threshold as part of the model (`--target-recall`, `--threshold`, the
//! `decision_threshold` metadata) and fine-tuning from pre-trained weights (`--weights`,
//! `train.freeze`).
#![cfg(feature = "train")]
use std::path::Path;

use crate::util::{
    TINY, curbfuse_fails, curbfuse_ok, read_json as json, simulated, tempdir, val_json, write,
};

fn train(dir: &Path, cfg: &str, data: &str, name: &str, extra: &[&str]) -> String {
    let c = dir.join(format!("{name}.toml"));
    write(&c, cfg);
    let c = c.display().to_string();
    let mut args = vec!["train", "--config", &c, "--data", data, "--name", name];
    args.extend_from_slice(extra);
    curbfuse_ok(dir, &args)
}

#[test]
fn a_target_recall_chooses_the_threshold_that_travels_with_the_model() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 60, 5).display().to_string();
    let out = train(dir, TINY, &data, "r", &["--target-recall", "1.0"]);
    let m = json(&dir.join("runs/train/r/metrics.json"));
    let op = &m["operating_point"];
    assert_eq!(op["target_recall"], 1.0, "{m}");
    assert_eq!(op["misses"], 0, "{op}");
    assert_eq!(op["recall"], 1.0, "{op}");
    let t = m["threshold"].as_f64().unwrap();
    assert_eq!(op["threshold"].as_f64(), Some(t));
    assert!(t > 0.0 && t < 1.0, "{t}");
    // At recall 1 no positive of val is missed, so the confusion matrix has no false negative.
    assert_eq!(m["confusion"][1][0], 0, "{m}");
    assert!(m["calibration"]["ece"].as_f64().is_some(), "{m}");
    assert!(
        out.contains("decision threshold") && out.contains("recall ≥ 1"),
        "{out}"
    );
    for png in ["pr_curve.png", "reliability.png"] {
        assert!(dir.join("runs/train/r").join(png).is_file(), "{png}");
    }

    // The export carries it; val on the burn weights and on the ONNX file decides at it and
    // reproduces training's report of its val split.
    let side = json(&dir.join("runs/train/r/model.json"));
    assert_eq!(side["decision_threshold"].as_f64(), Some(t), "{side}");
    assert_eq!(side["model_io_version"], 3);
    for model in ["runs/train/r/weights/best", "runs/train/r/best.onnx"] {
        let (v, _) = val_json(dir, model, &data, &[]);
        assert_eq!(v["threshold"].as_f64(), Some(t), "{model}");
        assert_eq!(v["confusion"], m["confusion"], "{model}");
    }

    // `--threshold` overrides it for one command; `export --threshold` records another.
    let (v, _) = val_json(
        dir,
        "runs/train/r/best.onnx",
        &data,
        &["--threshold", "0.5"],
    );
    assert_eq!(v["threshold"], 0.5);
    curbfuse_ok(
        dir,
        &[
            "export",
            "--weights",
            "runs/train/r/weights/best",
            "--out",
            "x/m.onnx",
            "--threshold",
            "0.25",
        ],
    );
    assert_eq!(json(&dir.join("x/model.json"))["decision_threshold"], 0.25);
    let p = curbfuse_ok(
        dir,
        &[
            "predict", "--model", "x/m.onnx", "--data", &data, "--json", "p.json",
        ],
    );
    let frames = json(&dir.join("p.json"));
    let frames = frames["frames"].as_array().unwrap();
    assert!(!frames.is_empty(), "{p}");
    for f in frames {
        let prob = f["p_positive"].as_f64().unwrap();
        let class = f["class"].as_str().unwrap();
        // Away from the threshold (f32 rounding) the class is p > 0.25.
        if (prob - 0.25).abs() > 1e-4 {
            assert_eq!(class == "positive", prob > 0.25, "{f}");
        }
    }

    // val's own operating point for another target, and bad values.
    let (v, out) = val_json(
        dir,
        "runs/train/r/best.onnx",
        &data,
        &["--split", "all", "--target-recall", "0.9"],
    );
    assert!(
        v["operating_point"]["recall"].as_f64().unwrap() >= 0.9,
        "{v}"
    );
    assert!(out.contains("operating point for recall ≥ 0.9"), "{out}");
    let err = curbfuse_fails(
        dir,
        &[
            "val",
            "--model",
            "runs/train/r/best.onnx",
            "--data",
            &data,
            "--threshold",
            "1.5",
        ],
        2,
    );
    assert!(err.contains("--threshold"), "{err}");
    let err = curbfuse_fails(
        dir,
        &[
            "train",
            "--data",
            &data,
            "--target-recall",
            "0",
            "--name",
            "bad",
        ],
        2,
    );
    assert!(err.contains("train.target_recall"), "{err}");
}

#[test]
fn fine_tuning_starts_from_the_weights_and_keeps_frozen_parts() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 40, 2).display().to_string();
    train(dir, TINY, &data, "pre", &[]);
    let weights = dir
        .join("runs/train/pre/weights/best")
        .display()
        .to_string();

    // The camera and the head frozen: only the Leddar branch moves.
    let frozen = format!("{TINY}freeze = [\"camera\", \"head\"]\n");
    let out = train(dir, &frozen, &data, "led", &["--weights", &weights]);
    assert!(out.contains("results in"), "{out}");
    let load = |run: &str| {
        let p = dir.join("runs/train").join(run).join("weights/best");
        curb_model::Trained::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    };
    let values = |t: &curb_model::Trained| {
        let cam = t.model.camera.as_ref().expect("camera branch");
        let led = t.model.leddar.as_ref().expect("leddar branch");
        let v = |x: burn::tensor::TensorData| x.try_to_vec::<f32>().expect("f32 weights");
        (
            v(cam.convs[0].weight.val().into_data()),
            v(t.model.head[0].weight.val().into_data()),
            v(led.layers[0].weight.val().into_data()),
        )
    };
    let (pre, led) = (values(&load("pre")), values(&load("led")));
    assert_eq!(pre.0, led.0, "frozen camera weights moved");
    assert_eq!(pre.1, led.1, "frozen head weights moved");
    assert_ne!(pre.2, led.2, "the Leddar branch did not train");
    // Nothing frozen: the camera moves too.
    train(dir, TINY, &data, "free", &["--weights", &weights]);
    assert_ne!(pre.0, values(&load("free")).0);
    // Fine-tuning `cfg` from the pre-trained weights is refused (exit 2); its message.
    let refused = |name: &str, cfg: &str| {
        let c = dir.join(format!("{name}.toml"));
        write(&c, cfg);
        let c = c.display().to_string();
        let args = [
            "train",
            "--config",
            &c,
            "--data",
            &data,
            "--weights",
            &weights,
            "--name",
            name,
        ];
        curbfuse_fails(dir, &args, 2)
    };
    // Freezing every part: nothing would train.
    let err = refused(
        "all",
        &format!("{TINY}freeze = [\"camera\", \"leddar\", \"head\"]\n"),
    );
    assert!(err.contains("nothing would train"), "{err}");
    // Another architecture, naming what differs.
    let err = refused(
        "wide",
        &TINY.replace("head_widths = [16]", "head_widths = [32]"),
    );
    assert!(
        err.contains("architecture") && err.contains("head=32"),
        "{err}"
    );
    // Other preprocessing, naming the key that differs.
    let err = refused(
        "pf",
        &TINY.replace(
            "[model]\n",
            "[preprocess.image]\nper_frame = false\n\n[model]\n",
        ),
    );
    assert!(err.contains("preprocess.image.per_frame"), "{err}");
    // A refused start leaves no run directory behind.
    for name in ["all", "wide", "pf"] {
        assert!(!dir.join("runs/train").join(name).exists(), "{name}");
    }
    // Freezing without weights is a config error.
    let c = dir.join("f.toml");
    write(&c, format!("{TINY}freeze = [\"camera\"]\n"));
    let err = curbfuse_fails(
        dir,
        &[
            "train",
            "--config",
            &c.display().to_string(),
            "--data",
            &data,
        ],
        2,
    );
    assert!(err.contains("train.freeze"), "{err}");
}

#[test]
fn a_ground_profile_leddar_input_travels_with_the_model() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 40, 4).display().to_string();
    let cfg = TINY.replace(
        "[model]\n",
        "[preprocess.leddar.ground]\ndx_m = 0.25\nno_echo_height_m = -0.5\n\n[model]\n\
         branches = \"leddar\"\n",
    );
    train(dir, &cfg, &data, "g", &[]);
    // The metadata carries the input's definition, so the device computes the same inputs.
    let side = json(&dir.join("runs/train/g/model.json"));
    let ground = &side["leddar_preprocessing"]["ground"];
    assert_eq!(ground["dx_m"], 0.25, "{side}");
    assert_eq!(ground["no_echo_height_m"], -0.5, "{side}");
    // burn and tract see the same inputs from the dataset's own mounting.
    let mut reports = Vec::new();
    for model in ["runs/train/g/weights/best", "runs/train/g/best.onnx"] {
        reports.push(val_json(dir, model, &data, &[]).0["confusion"].clone());
    }
    assert_eq!(reports[0], reports[1]);
    // One frame with the device's mounting; a file that is not one is refused.
    let leddar = "1.3,1.3,1.4,1.4,1.5,1.6,1.7,1.8,1.9,2.1,2.3,2.5,2.8,3.1,3.5,4.0";
    let geometry = dir.join("mount.toml");
    write(
        &geometry,
        "[leddar]\nmount_height_m = 0.8\nchannel_depression_deg = [16, 18, 20, 22, 24, 26, 28, \
         30, 32, 34, 36, 38, 40, 42, 44, 46]\n",
    );
    let out = curbfuse_ok(
        dir,
        &[
            "predict",
            "--model",
            "runs/train/g/best.onnx",
            "--leddar",
            leddar,
            "--leddar-geometry",
            &geometry.display().to_string(),
        ],
    );
    assert!(out.contains("p_positive"), "{out}");
    write(
        &geometry,
        "[leddar]\nmount_height_m = -1.0\nchannel_depression_deg = [10]\n",
    );
    let err = curbfuse_fails(
        dir,
        &[
            "predict",
            "--model",
            "runs/train/g/best.onnx",
            "--leddar",
            leddar,
            "--leddar-geometry",
            &geometry.display().to_string(),
        ],
        2,
    );
    assert!(
        err.contains("mount.toml") && err.contains("mount_height_m"),
        "{err}"
    );
}

#[test]
fn a_per_frame_standardized_camera_input_travels_with_the_model_and_ignores_exposure() {
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 40, 6);
    let d = data.display().to_string();
    let cfg = TINY.replace(
        "[model]\n",
        "[preprocess.image]\nper_frame = true\n\n[model]\nbranches = \"camera\"\n",
    );
    train(dir, &cfg, &d, "s", &[]);
    let side = json(&dir.join("runs/train/s/model.json"));
    assert_eq!(side["image_preprocessing"]["per_frame"], true, "{side}");
    let mut reports = Vec::new();
    for model in ["runs/train/s/weights/best", "runs/train/s/best.onnx"] {
        reports.push(val_json(dir, model, &d, &[]).0["confusion"].clone());
    }
    assert_eq!(reports[0], reports[1]);
    // One frame at a third of its exposure, and the same frame at twice that plus an offset
    // (at most 2·85 + 10, no clipping): the device feeds the network the same input for both.
    let gray = match image::open(data.join("images/000000.png")) {
        Ok(i) => i.to_luma8(),
        Err(e) => panic!("simulated image: {e}"),
    };
    let dim = image::GrayImage::from_fn(gray.width(), gray.height(), |x, y| {
        image::Luma([gray.get_pixel(x, y)[0] / 3])
    });
    let bright = image::GrayImage::from_fn(gray.width(), gray.height(), |x, y| {
        image::Luma([dim.get_pixel(x, y)[0] * 2 + 10])
    });
    let mut inputs = Vec::new();
    for (name, img) in [("dim", &dim), ("bright", &bright)] {
        let path = dir.join(format!("{name}.png"));
        if let Err(e) = img.save(&path) {
            panic!("{}: {e}", path.display());
        }
        let dump = dir.join(format!("{name}.json"));
        let out = curbfuse_ok(
            dir,
            &[
                "predict",
                "--model",
                "runs/train/s/best.onnx",
                "--image",
                &path.display().to_string(),
                "--dump",
                &dump.display().to_string(),
            ],
        );
        assert!(out.contains("p_positive"), "{out}");
        let values: Vec<f64> = json(&dump)["image"]
            .as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default();
        assert_eq!(values.len(), 225 * 225, "{name}");
        inputs.push(values);
    }
    let n = inputs[0].len() as f64;
    let mean = inputs[0].iter().sum::<f64>() / n;
    let var = inputs[0].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    assert!(
        mean.abs() < 1e-3 && (var - 1.0).abs() < 1e-3,
        "mean {mean}, variance {var}"
    );
    let worst = inputs[0]
        .iter()
        .zip(&inputs[1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "exposure changed the input by {worst}");
}
