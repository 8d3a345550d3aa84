//! curb-infer end to end on tiny hand-built ONNX graphs that follow (or break) the model I/O
//! contract: inputs `image` `[batch,1,225,225]` / `leddar` `[batch,16]`, output `logits`
//! `[batch,2]`. The graphs are small enough that the expected logits are computed here by hand:
//! `logits = concat(mean(image), leddar) · W + b`.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use curb_data::preprocess::IMAGE_PIXELS;
use curb_data::{GrayFrame, LeddarGeometry, Preprocess};
use curb_fs::AtPath;
use curb_infer::meta::{Branches, ModelMeta};
use curb_infer::{Batch, InferOptions, OnnxModel, Result};
use prost::Message;
use tract_onnx::pb;

fn dim_value(d: &Dim) -> pb::tensor_shape_proto::Dimension {
    use pb::tensor_shape_proto::dimension::Value;
    pb::tensor_shape_proto::Dimension {
        denotation: String::new(),
        value: Some(match d {
            Dim::N(n) => Value::DimValue(*n),
            Dim::P(p) => Value::DimParam(p.to_string()),
        }),
    }
}

enum Dim {
    N(i64),
    P(&'static str),
}

fn value_info(name: &str, dims: &[Dim]) -> pb::ValueInfoProto {
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: 1,
                shape: Some(pb::TensorShapeProto {
                    dim: dims.iter().map(dim_value).collect(),
                }),
            })),
        }),
        doc_string: String::new(),
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attrs: Vec<pb::AttributeProto>) -> pb::NodeProto {
    pb::NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        attribute: attrs,
        ..Default::default()
    }
}

fn int_attr(name: &str, i: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: 2,
        i,
        ..Default::default()
    }
}

fn init(name: &str, dims: &[i64], data: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        dims: dims.to_vec(),
        data_type: 1,
        float_data: data.to_vec(),
        name: name.into(),
        ..Default::default()
    }
}

/// Weight `W[k, 2]`: row k = [0.1 k, −0.05 k + 0.3]; bias [0.25, −0.5].
fn weights(k: usize) -> Vec<f32> {
    (0..k)
        .flat_map(|i| [0.1 * i as f32, -0.05 * i as f32 + 0.3])
        .collect()
}
const BIAS: [f32; 2] = [0.25, -0.5];

/// Expected logits for one frame (`image` normalized values, `leddar` normalized values).
fn expected(b: Branches, image: &[f32], leddar: &[f32]) -> [f32; 2] {
    let mut feats = Vec::new();
    if b.uses_camera() {
        feats.push(image.iter().map(|&v| v as f64).sum::<f64>() as f32 / image.len() as f32);
    }
    if b.uses_leddar() {
        feats.extend_from_slice(leddar);
    }
    let w = weights(feats.len());
    let mut out = BIAS;
    for (i, f) in feats.iter().enumerate() {
        out[0] += f * w[2 * i];
        out[1] += f * w[2 * i + 1];
    }
    out
}

struct Spec {
    branches: Branches,
    batch: Dim,
    leddar_channels: i64,
    meta: Option<Vec<(String, String)>>,
    output_name: &'static str,
}

fn spec(branches: Branches) -> Spec {
    Spec {
        branches,
        batch: Dim::P("batch"),
        leddar_channels: 16,
        meta: Some(ModelMeta::new("0.1.0", Preprocess::default(), branches, "test").to_props()),
        output_name: "logits",
    }
}

fn batch_dim(d: &Dim) -> Dim {
    match d {
        Dim::N(n) => Dim::N(*n),
        Dim::P(p) => Dim::P(p),
    }
}

fn write_model(dir: &Path, s: &Spec) -> Result<std::path::PathBuf> {
    let mut g = pb::GraphProto {
        name: "tiny".into(),
        ..Default::default()
    };
    let mut feats = Vec::new();
    let mut k = 0usize;
    if s.branches.uses_camera() {
        g.input.push(value_info(
            "image",
            &[batch_dim(&s.batch), Dim::N(1), Dim::N(225), Dim::N(225)],
        ));
        g.node
            .push(node("GlobalAveragePool", &["image"], "gap", vec![]));
        g.node.push(node(
            "Flatten",
            &["gap"],
            "img_feat",
            vec![int_attr("axis", 1)],
        ));
        feats.push("img_feat");
        k += 1;
    }
    if s.branches.uses_leddar() {
        g.input.push(value_info(
            "leddar",
            &[batch_dim(&s.batch), Dim::N(s.leddar_channels)],
        ));
        feats.push("leddar");
        k += s.leddar_channels as usize;
    }
    let x = if feats.len() == 2 {
        g.node
            .push(node("Concat", &feats, "feats", vec![int_attr("axis", 1)]));
        "feats"
    } else {
        feats[0]
    };
    g.initializer.push(init("W", &[k as i64, 2], &weights(k)));
    g.initializer.push(init("B", &[2], &BIAS));
    g.node.push(node("MatMul", &[x, "W"], "mm", vec![]));
    g.node
        .push(node("Add", &["mm", "B"], s.output_name, vec![]));
    g.output
        .push(value_info(s.output_name, &[batch_dim(&s.batch), Dim::N(2)]));
    let m = pb::ModelProto {
        ir_version: 8,
        opset_import: vec![pb::OperatorSetIdProto {
            domain: String::new(),
            version: 13,
        }],
        producer_name: "curb-infer test".into(),
        graph: Some(g),
        metadata_props: s
            .meta
            .iter()
            .flatten()
            .map(|(k, v)| pb::StringStringEntryProto {
                key: k.clone(),
                value: v.clone(),
            })
            .collect(),
        ..Default::default()
    };
    let path = dir.join("m.onnx");
    std::fs::write(&path, m.encode_to_vec()).at(&path)?;
    Ok(path)
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn frame(seed: u32) -> GrayFrame {
    GrayFrame(
        (0..IMAGE_PIXELS as u32)
            .map(|i| ((i.wrapping_mul(2654435761).wrapping_add(seed * 97)) >> 24) as u8)
            .collect(),
    )
}

fn leddar(seed: u32) -> curb_data::LeddarDistances {
    let mut d = [None; 16];
    for (i, v) in d.iter_mut().enumerate() {
        if !(i as u32 + seed).is_multiple_of(5) {
            *v = Some(0.5 + 0.37 * ((i as u32 * 7 + seed) % 13) as f32);
        }
    }
    d
}

fn assert_close(got: [f32; 2], want: [f32; 2]) {
    for k in 0..2 {
        assert!(
            (got[k] - want[k]).abs() < 1e-4,
            "logits {got:?}, expected {want:?}"
        );
    }
}

#[test]
fn runs_every_branch_single_and_batched() -> Result<()> {
    for b in [Branches::Fusion, Branches::Camera, Branches::Leddar] {
        let dir = tmp();
        let path = write_model(dir.path(), &spec(b))?;
        let mut m = OnnxModel::load(&path, InferOptions::default())?;
        assert_eq!(m.branches(), b);
        assert_eq!(m.fixed_batch(), None);
        let pre = m.preprocess();
        let mut batch = Batch::new();
        let mut want = Vec::new();
        for s in 0..5 {
            let (f, l) = (frame(s), leddar(s));
            batch.push(b, &pre, Some(&f), Some(&l), &LeddarGeometry::default())?;
            want.push(expected(
                b,
                &pre.image.normalize(&f),
                &pre.leddar.apply(&l, &LeddarGeometry::default()),
            ));
            let one = m.run_frame(Some(&f), Some(&l), &LeddarGeometry::default())?;
            assert_close(one, want[s as usize]);
        }
        let got = m.run(&batch)?;
        assert_eq!(got.len(), 5);
        for (g, w) in got.iter().zip(&want) {
            assert_close(*g, *w);
        }
    }
    Ok(())
}

#[test]
fn two_threads_give_the_same_logits() -> Result<()> {
    let dir = tmp();
    let path = write_model(dir.path(), &spec(Branches::Fusion))?;
    let mut one = OnnxModel::load(&path, InferOptions::default())?;
    let mut two = OnnxModel::load(
        &path,
        InferOptions {
            threads: 2,
            ..InferOptions::default()
        },
    )?;
    assert_eq!(two.threads(), 2);
    let (f, l) = (frame(3), leddar(3));
    assert_close(
        one.run_frame(Some(&f), Some(&l), &LeddarGeometry::default())?,
        two.run_frame(Some(&f), Some(&l), &LeddarGeometry::default())?,
    );
    Ok(())
}

/// `n` fusion frames in one batch (default preprocessing) and the logits each should give.
fn fusion_frames(n: u32) -> Result<(Batch, Vec<[f32; 2]>)> {
    let pre = Preprocess::default();
    let geometry = LeddarGeometry::default();
    let mut batch = Batch::new();
    let mut want = Vec::new();
    for k in 0..n {
        let (f, l) = (frame(k), leddar(k));
        batch.push(Branches::Fusion, &pre, Some(&f), Some(&l), &geometry)?;
        let img = pre.image.normalize(&f);
        want.push(expected(
            Branches::Fusion,
            &img,
            &pre.leddar.apply(&l, &geometry),
        ));
    }
    Ok((batch, want))
}

#[test]
fn workers_return_every_frame_in_order_on_every_plan() -> Result<()> {
    let dir = tmp();
    let path = write_model(dir.path(), &spec(Branches::Fusion))?;
    let mut fixed = spec(Branches::Fusion);
    fixed.batch = Dim::N(2);
    let fixed_dir = tmp();
    let fixed_path = write_model(fixed_dir.path(), &fixed)?;
    let pre = Preprocess::default();
    let geometry = LeddarGeometry::default();
    // 7 frames: shares of uneven size, and a last run of a fixed-batch plan that is padded.
    let (batch, want) = fusion_frames(7)?;
    let plans = [
        (&path, None),
        (&path, Some(1)),
        (&path, Some(3)),
        (&fixed_path, None),
    ];
    for (p, b) in plans {
        for workers in [1, 2, 3, 8] {
            let mut m = OnnxModel::load(
                p,
                InferOptions {
                    workers,
                    batch: b,
                    ..InferOptions::default()
                },
            )?;
            assert_eq!(m.workers(), workers);
            let got = m.run(&batch)?;
            assert_eq!(got.len(), 7, "plan {b:?}, {workers} workers");
            for (g, w) in got.iter().zip(&want) {
                assert_close(*g, *w);
            }
            // A batch smaller than the workers, and an empty one.
            let mut two = Batch::new();
            for k in 0..2 {
                two.push(
                    Branches::Fusion,
                    &pre,
                    Some(&frame(k)),
                    Some(&leddar(k)),
                    &geometry,
                )?;
            }
            let got = m.run(&two)?;
            assert_eq!(got.len(), 2);
            assert_close(got[1], want[1]);
            assert!(m.run(&Batch::new())?.is_empty());
        }
    }
    Ok(())
}

#[test]
fn frames_and_stream_plans_fix_their_batch_and_give_every_frame() -> Result<()> {
    let dir = tmp();
    let path = write_model(dir.path(), &spec(Branches::Fusion))?;
    // 11 frames: whole runs of the frames plan (and a padded one, for a plan of several).
    let (batch, want) = fusion_frames(11)?;
    for workers in [1, 3] {
        for (opts, fixed) in [
            (InferOptions::frames(workers), curb_infer::FRAMES_BATCH),
            (InferOptions::stream(workers), 1),
        ] {
            let mut m = OnnxModel::load(&path, opts)?;
            assert_eq!(m.fixed_batch(), Some(fixed), "{opts:?}");
            assert_eq!(m.workers(), workers, "{opts:?}");
            let got = m.run(&batch)?;
            assert_eq!(got.len(), want.len(), "{opts:?}");
            for (g, w) in got.iter().zip(&want) {
                assert_close(*g, *w);
            }
        }
    }
    Ok(())
}

#[test]
fn fixed_batch_models_run_in_chunks() -> Result<()> {
    let dir = tmp();
    let mut s = spec(Branches::Leddar);
    s.batch = Dim::N(2);
    let path = write_model(dir.path(), &s)?;
    let mut m = OnnxModel::load(&path, InferOptions::default())?;
    assert_eq!(m.fixed_batch(), Some(2));
    let pre = m.preprocess();
    let mut batch = Batch::new();
    for s in 0..3 {
        batch.push(
            Branches::Leddar,
            &pre,
            None,
            Some(&leddar(s)),
            &LeddarGeometry::default(),
        )?;
    }
    let got = m.run(&batch)?;
    assert_eq!(got.len(), 3);
    assert_close(
        got[2],
        expected(
            Branches::Leddar,
            &[],
            &pre.leddar.apply(&leddar(2), &LeddarGeometry::default()),
        ),
    );
    Ok(())
}

fn load_err(s: &Spec) -> String {
    let dir = tmp();
    let path = write_model(dir.path(), s).expect("write");
    OnnxModel::load(&path, InferOptions::default())
        .expect_err("model should have been refused")
        .to_string()
}

#[test]
fn refuses_models_outside_the_contract() {
    let mut s = spec(Branches::Fusion);
    s.meta = None;
    let e = load_err(&s);
    assert!(e.contains("m.onnx") && e.contains("missing"), "{e}");

    let mut s = spec(Branches::Fusion);
    if let Some(m) = s.meta.as_mut() {
        for (k, v) in m.iter_mut() {
            if k == "model_io_version" {
                *v = "99".into();
            }
        }
    }
    let e = load_err(&s);
    assert!(e.contains("model_io_version") && e.contains("99"), "{e}");

    let mut s = spec(Branches::Leddar);
    s.leddar_channels = 8;
    let e = load_err(&s);
    assert!(
        e.contains("input `leddar`") && e.contains("[batch, 16]"),
        "{e}"
    );

    let mut s = spec(Branches::Leddar);
    s.output_name = "out";
    let e = load_err(&s);
    assert!(e.contains("outputs") && e.contains("logits"), "{e}");

    // Metadata says fusion but the graph only has the Leddar input.
    let mut s = spec(Branches::Leddar);
    s.meta = Some(ModelMeta::new("0.1.0", Preprocess::default(), Branches::Fusion, "").to_props());
    let e = load_err(&s);
    assert!(e.contains("fusion") && e.contains("image"), "{e}");
}

#[test]
fn missing_branch_input_is_a_clear_error() -> Result<()> {
    let dir = tmp();
    let path = write_model(dir.path(), &spec(Branches::Fusion))?;
    let mut m = OnnxModel::load(&path, InferOptions::default())?;
    let e = m
        .run_frame(None, Some(&leddar(0)), &LeddarGeometry::default())
        .err()
        .map(|e| e.to_string());
    assert!(
        e.as_deref().is_some_and(|e| e.contains("camera image")),
        "{e:?}"
    );
    Ok(())
}
