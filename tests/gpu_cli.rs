//! Training and evaluation on burn's wgpu backend (in the test build), checked against
//! burn-flex on the CPU. Runs wherever a Vulkan, Metal or DX12 adapter exists: in CI on Mesa's
//! software Vulkan driver (lavapipe, `ci/lavapipe.sh`), where `CURBFUSE_REQUIRE_WGPU=1` makes a
//! missing adapter a failure; elsewhere such a test says on one line that it skips.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use crate::util::{TINY, curbfuse_fails, curbfuse_ok, read, simulated, tempdir, write};
use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::loss::CrossEntropyLossConfig;
use burn::prelude::{Device, Tensor};
use curb_model::{DeviceChoice, FusionNetConfig};

/// The wgpu device, or `None` (and one line saying so) where no adapter can be opened and
/// `CURBFUSE_REQUIRE_WGPU` is not set.
fn wgpu_or_skip(test: &str) -> Option<Device> {
    match curb_model::device::open(DeviceChoice::Wgpu) {
        Ok(d) => Some(d),
        Err(e) if std::env::var_os("CURBFUSE_REQUIRE_WGPU").is_none() => {
            eprintln!("{test}: skipped, {e}");
            None
        }
        Err(e) => panic!("CURBFUSE_REQUIRE_WGPU is set: {e}"),
    }
}

/// The gradient of every float parameter, in the module's visiting order.
struct Grads<'a> {
    grads: &'a burn::tensor::Gradients,
    out: Vec<Vec<f32>>,
}

impl ModuleVisitor for Grads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = param.val().grad(self.grads) {
            self.out.push(g.into_data().try_into_vec::<f32>().unwrap());
        }
    }
}

/// Loss and parameter gradients of one step of `net` (weights from `bytes`) on `device`.
fn first_step(net: &FusionNetConfig, bytes: &[u8], device: &Device) -> (f32, Vec<Vec<f32>>) {
    let ad = device.clone().autodiff();
    let model =
        curb_model::checkpoint::load_record_into(net.init(&ad), bytes, Path::new("(memory)"))
            .unwrap();
    let b = curb_data::loader::Batch::synthetic(6, 1);
    let (img, led, y) = curb_model::train::batch_tensors(&b, &ad);
    let loss = CrossEntropyLossConfig::new()
        .init(&ad)
        .forward(model.forward(img, led), y);
    let value = loss.clone().into_data().try_into_vec::<f32>().unwrap()[0];
    let grads = loss.backward();
    let mut v = Grads {
        grads: &grads,
        out: Vec::new(),
    };
    model.visit(&mut v);
    (value, v.out)
}

/// The first training step on wgpu gives burn-flex's loss and gradients. The loss within 1e-4
/// (relative). Without BatchNorm every gradient element within 1e-4 of its parameter's largest
/// (observed: 4e-6). With BatchNorm, where curb-model's fused kernels on the CPU meet burn's own
/// operations on the GPU and the statistics of a 6-frame batch amplify rounding (the gradients of
/// gamma and of the conv biases are sums with heavy cancellation), each parameter's gradient
/// within 3 % in L2 (observed: at most 1.4 %).
#[test]
fn first_step_on_wgpu_matches_burn_flex() {
    let Some(wgpu) = wgpu_or_skip("first_step_on_wgpu_matches_burn_flex") else {
        return;
    };
    for batchnorm in [false, true] {
        let net = FusionNetConfig::new()
            .with_conv_channels(vec![4, 6, 8, 8, 8])
            .with_batchnorm(batchnorm)
            .with_ann_widths(vec![8, 8])
            .with_head_widths(vec![16]);
        let cpu = Device::flex();
        cpu.seed(5);
        let bytes = curb_model::checkpoint::model_bytes(&net.init(&cpu)).unwrap();
        let (loss_cpu, g_cpu) = first_step(&net, &bytes, &cpu);
        let (loss_gpu, g_gpu) = first_step(&net, &bytes, &wgpu);
        assert!(
            (loss_cpu - loss_gpu).abs() <= 1e-4 * loss_cpu.abs(),
            "batchnorm {batchnorm}: loss {loss_cpu} on the CPU, {loss_gpu} on wgpu"
        );
        assert_eq!(g_cpu.len(), g_gpu.len());
        assert!(g_cpu.len() >= 18, "{} gradients", g_cpu.len());
        let norm = |v: &mut dyn Iterator<Item = f32>| v.map(|x| x * x).sum::<f32>().sqrt();
        for (i, (c, g)) in g_cpu.iter().zip(&g_gpu).enumerate() {
            assert_eq!(c.len(), g.len());
            if batchnorm {
                let diff = norm(&mut c.iter().zip(g).map(|(a, b)| a - b));
                let rel = diff / norm(&mut c.iter().copied()).max(1e-12);
                assert!(
                    rel <= 3e-2,
                    "with BatchNorm: parameter {i}: gradients differ by {rel} (L2)"
                );
            } else {
                let scale = c.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-12);
                let worst = c.iter().zip(g).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    worst <= 1e-4 * scale,
                    "parameter {i}: gradients differ by {worst} (largest {scale})"
                );
            }
        }
    }
}

/// `(id, [predicted, logit_negative, logit_positive])` per frame of a `val --predictions`
/// CSV, sorted by id.
fn predictions(path: &Path) -> Vec<(String, Vec<f64>)> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header = r.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (id, pred) = (col("id"), col("predicted"));
    let (l0, l1) = (col("logit_negative"), col("logit_positive"));
    let mut v: Vec<(String, Vec<f64>)> = r
        .records()
        .map(|rec| {
            let rec = rec.unwrap();
            let num = |i: usize| rec[i].parse::<f64>().unwrap();
            let positive = f64::from(u8::from(&rec[pred] == "positive"));
            (rec[id].to_string(), vec![positive, num(l0), num(l1)])
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// A run started on wgpu is killed after its first epoch and resumed on the CPU; its loss falls,
/// and its weights evaluate alike under burn on wgpu, burn on the CPU and the exported ONNX model
/// under tract.
#[test]
fn train_on_wgpu_resume_on_cpu_and_evaluate_anywhere() {
    if wgpu_or_skip("train_on_wgpu_resume_on_cpu_and_evaluate_anywhere").is_none() {
        return;
    }
    let tmp = tempdir();
    let dir = tmp.path();
    let data = simulated(dir, 64, 3).display().to_string();
    let cfg = dir.join("tiny.toml");
    write(&cfg, TINY.replace("epochs = 3", "epochs = 4"));
    let cfg = cfg.display().to_string();

    let mut child = Command::new(env!("CARGO_BIN_EXE_curbfuse"))
        .args([
            "train", "--config", &cfg, "--data", &data, "--name", "gpu", "--device", "wgpu",
        ])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut seen = Vec::new();
    if let Some(err) = child.stderr.take() {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let done = line.starts_with("epoch   1");
            seen.push(line);
            if done {
                break;
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        seen.iter()
            .any(|l| l.starts_with("train:") && l.contains("on wgpu")),
        "{seen:#?}"
    );
    let run = dir.join("runs/train/gpu");
    assert!(run.join("weights/last.ckpt").is_file(), "{seen:#?}");
    let stored = read(&run.join("config.toml"));
    assert!(stored.contains("device = \"wgpu\""), "{stored}");

    let out = curbfuse_ok(
        dir,
        &["train", "--resume", "--name", "gpu", "--device", "cpu"],
    );
    assert!(out.contains("best epoch"), "{out}");
    let csv = read(&run.join("results.csv"));
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 4, "{csv}");
    let loss = |l: &str| l.split(',').nth(3).and_then(|v| v.parse::<f64>().ok());
    assert!(
        matches!((loss(rows[0]), loss(rows[3])), (Some(a), Some(b)) if b < a),
        "train loss did not fall: {csv}"
    );
    let onnx = run.join("best.onnx");
    assert!(onnx.is_file());

    let weights = run.join("weights/best").display().to_string();
    let val = |model: &str, device: &str, tag: &str| {
        let p = dir.join(format!("{tag}.csv"));
        curbfuse_ok(
            dir,
            &[
                "val",
                "--model",
                model,
                "--data",
                &data,
                "--split",
                "all",
                "--device",
                device,
                "--predictions",
                &p.display().to_string(),
            ],
        );
        predictions(&p)
    };
    let on_gpu = val(&weights, "wgpu", "gpu");
    let on_cpu = val(&weights, "cpu", "cpu");
    let on_tract = val(&onnx.display().to_string(), "cpu", "tract");
    assert_eq!(on_gpu.len(), 64);
    for other in [&on_cpu, &on_tract] {
        assert_eq!(other.len(), on_gpu.len());
        for ((id_a, a), (id_b, b)) in on_gpu.iter().zip(other.iter()) {
            assert_eq!(id_a, id_b);
            let margin = (a[2] - a[1]).abs();
            for k in 1..3 {
                assert!(
                    (a[k] - b[k]).abs() <= 1e-3,
                    "{id_a}: logits {a:?} against {b:?}"
                );
            }
            if margin > 1e-3 {
                assert_eq!(a[0], b[0], "{id_a}: class {a:?} against {b:?}");
            }
        }
    }
    // An ONNX model runs on tract: asking for a GPU there is refused.
    let err = curbfuse_fails(
        dir,
        &[
            "val",
            "--model",
            &onnx.display().to_string(),
            "--data",
            &data,
            "--device",
            "wgpu",
        ],
        2,
    );
    assert!(err.contains("--device"), "{err}");
}
