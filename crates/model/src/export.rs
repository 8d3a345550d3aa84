//! ONNX export of a trained FusionNet per the model I/O contract (data_specs/model-io.md):
//! inputs `image` f32 `[batch, 1, 225, 225]` and/or `leddar` f32 `[batch, 16]`, output `logits`
//! f32 `[batch, 2]`, contract metadata in `metadata_props` and a `model.json` sidecar.
//!
//! burn-onnx 0.22's `OnnxExporter::export_dynamic` is tried first. For the two-input FusionNet it
//! fails with "dimension matches 2 dynamic source axes and is ambiguous": both inputs carry the
//! batch axis, so every batch-sized dimension downstream has two equally good sources and the
//! resolver refuses to pick one. The workaround (used whenever `export_dynamic` fails, and
//! recorded in [`Exported::dynamic_export_error`]): export at batch 1 with `OnnxExporter::export`,
//! then edit the protobuf — input/output dim 0 → `dim_param "batch"`, Reshape shape constants
//! `[1, …]` → `[-1, …]`, `value_info` cleared (it holds batch-1 shapes) — and rename the
//! `tensor_<id>` boundary names to the contract's names in the same pass.
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_onnx::export::{AxisSpec, InputSpec, OnnxExporter};
use curb_data::contract::{BATCH_DIM, LOGITS_OUTPUT, ModelMeta};
use curb_fs::AtPath;
use onnx_ir::{Message, ModelProto};

use crate::error::{Error, Result};
use crate::model::{Branches, FusionNet, IMAGE_SIZE, N_CHANNELS};
use crate::trained::Trained;

/// ONNX tensor element type INT64.
const ONNX_INT64: i32 = 7;

/// An exported model.
#[derive(Debug, Clone)]
pub struct Exported {
    /// The serialized ONNX model (contract names, symbolic batch, metadata).
    pub bytes: Vec<u8>,
    /// The metadata written into it.
    pub meta: ModelMeta,
    /// Why `export_dynamic` could not be used (`None` when it was).
    pub dynamic_export_error: Option<String>,
}

fn export_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Internal(format!("ONNX export ({what}): {e}"))
}

fn image_spec() -> InputSpec {
    InputSpec::new([
        AxisSpec::dynamic(BATCH_DIM),
        AxisSpec::Static,
        AxisSpec::Static,
        AxisSpec::Static,
    ])
}

fn leddar_spec() -> InputSpec {
    InputSpec::new([AxisSpec::dynamic(BATCH_DIM), AxisSpec::Static])
}

/// Trace `net` with burn-onnx: `export_dynamic` (batch 2 vs 3) first, else `export` at batch 1.
/// Returns the raw bytes and the dynamic exporter's error, if it failed.
fn trace(net: &FusionNet, device: &Device) -> Result<(Vec<u8>, Option<String>)> {
    let img = |n: usize| Tensor::<4>::zeros([n, 1, IMAGE_SIZE, IMAGE_SIZE], device);
    let led = |n: usize| Tensor::<2>::zeros([n, N_CHANNELS], device);
    let ex = OnnxExporter::new();
    let dynamic = match net.branches() {
        Branches::Fusion => ex.export_dynamic(
            net,
            (img(2), led(2)),
            (img(3), led(3)),
            &[image_spec(), leddar_spec()],
            |m: &FusionNet, (i, l)| m.forward(Some(i), Some(l)),
        ),
        Branches::Camera => {
            ex.export_dynamic(net, img(2), img(3), &[image_spec()], |m: &FusionNet, i| {
                m.forward(Some(i), None)
            })
        }
        Branches::Leddar => {
            ex.export_dynamic(net, led(2), led(3), &[leddar_spec()], |m: &FusionNet, l| {
                m.forward(None, Some(l))
            })
        }
    };
    let err = match dynamic {
        Ok(m) => return Ok((m.into_bytes(), None)),
        Err(e) => e.to_string(),
    };
    let fixed = match net.branches() {
        Branches::Fusion => ex.export(net, (img(1), led(1)), |m: &FusionNet, (i, l)| {
            m.forward(Some(i), Some(l))
        }),
        Branches::Camera => ex.export(net, img(1), |m: &FusionNet, i| m.forward(Some(i), None)),
        Branches::Leddar => ex.export(net, led(1), |m: &FusionNet, l| m.forward(None, Some(l))),
    }
    .map_err(|e| export_err("static export at batch 1", e))?;
    Ok((fixed.into_bytes(), Some(err)))
}

/// Export `net` (in validation mode) with contract metadata `meta`. The branches in `meta` must
/// match the network's.
pub fn export_onnx(net: &FusionNet, meta: &ModelMeta, device: &Device) -> Result<Exported> {
    if net.branches() != meta.branches {
        return Err(Error::Internal(format!(
            "export: metadata says {} but the network is {}",
            meta.branches,
            net.branches()
        )));
    }
    let (raw, dynamic_export_error) = trace(net, device)?;
    let bytes = patch_model(&raw, meta, dynamic_export_error.is_some())?;
    Ok(Exported {
        bytes,
        meta: meta.clone(),
        dynamic_export_error,
    })
}

/// The sidecar path of a model file: `model.json` in the same directory.
pub fn sidecar_path(onnx: &Path) -> PathBuf {
    onnx.with_file_name("model.json")
}

/// Export a trained checkpoint to `out` (atomically) and write `model.json` beside it.
pub fn export_trained(trained: &Trained, out: &Path, curbfuse_version: &str) -> Result<Exported> {
    let run_id = if trained.header.run_id.is_empty() {
        run_id_from_path(&trained.path)
    } else {
        trained.header.run_id.clone()
    };
    let meta = ModelMeta::new(
        curbfuse_version,
        trained.preprocess,
        trained.branches(),
        &run_id,
    )
    .with_run_split(trained.header.run_split.clone())
    .with_threshold(trained.header.decision_threshold);
    let exported = export_onnx(&trained.model, &meta, &trained.device)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).at(dir)?;
    }
    curb_data::write::write_atomic(out, &exported.bytes)?;
    let side = sidecar_path(out);
    curb_data::write::write_atomic(&side, exported.meta.to_json().as_bytes())?;
    Ok(exported)
}

/// `runs/train/<name>/weights/best.ckpt` → `<name>`; else the file stem.
fn run_id_from_path(p: &Path) -> String {
    let parent = p.parent();
    if parent
        .and_then(|d| d.file_name())
        .is_some_and(|n| n == "weights")
        && let Some(name) = parent.and_then(|d| d.parent()).and_then(|d| d.file_name())
    {
        return name.to_string_lossy().into_owned();
    }
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Rewrite a traced model into the contract: rename boundaries, make dim 0 the `batch` symbol,
/// (when `fixed_batch`, i.e. traced at batch 1) turn Reshape targets `[1, …]` into `[-1, …]`,
/// clear `value_info`, and set `metadata_props` from `meta`.
pub fn patch_model(bytes: &[u8], meta: &ModelMeta, fixed_batch: bool) -> Result<Vec<u8>> {
    let mut model = ModelProto::parse_from_bytes(bytes).map_err(|e| export_err("parse", e))?;
    let graph = model
        .graph
        .as_mut()
        .ok_or_else(|| export_err("patch", "the exported model has no graph"))?;

    // Boundary renames: inputs in forward order (image before leddar), the one output.
    let initializers: HashSet<String> = graph.initializer.iter().map(|t| t.name.clone()).collect();
    let mut rename: HashMap<String, String> = HashMap::new();
    let expected = meta.branches.input_names();
    let inputs: Vec<usize> = (0..graph.input.len())
        .filter(|&i| !initializers.contains(&graph.input[i].name))
        .collect();
    if inputs.len() != expected.len() {
        return Err(export_err(
            "patch",
            format!(
                "traced graph has {} runtime inputs, a {} model needs {}",
                inputs.len(),
                meta.branches,
                expected.len()
            ),
        ));
    }
    for (&i, &name) in inputs.iter().zip(expected) {
        rename.insert(graph.input[i].name.clone(), name.to_string());
    }
    if graph.output.len() != 1 {
        return Err(export_err(
            "patch",
            format!(
                "traced graph has {} outputs, expected 1",
                graph.output.len()
            ),
        ));
    }
    rename.insert(graph.output[0].name.clone(), LOGITS_OUTPUT.to_string());

    for vi in graph.input.iter_mut().chain(graph.output.iter_mut()) {
        let is_runtime = rename.contains_key(&vi.name);
        if let Some(new) = rename.get(&vi.name) {
            vi.name = new.clone();
        }
        if !is_runtime {
            continue;
        }
        let shape = vi
            .type_
            .mut_or_insert_default()
            .mut_tensor_type()
            .shape
            .mut_or_insert_default();
        if let Some(d0) = shape.dim.first_mut() {
            d0.set_dim_param(BATCH_DIM.to_string());
        }
    }
    for node in graph.node.iter_mut() {
        for name in node.input.iter_mut().chain(node.output.iter_mut()) {
            if let Some(new) = rename.get(name) {
                *name = new.clone();
            }
        }
    }
    // Value infos carry the traced (batch-1) intermediate shapes; tract and onnxruntime infer
    // them again.
    graph.value_info.clear();

    if fixed_batch {
        fix_reshape_batch(graph)?;
    }

    model.metadata_props.clear();
    for (key, value) in meta.to_props() {
        // The entry type is not re-exported by onnx-ir; build it in place by inference.
        model.metadata_props.push(Default::default());
        if let Some(e) = model.metadata_props.last_mut() {
            e.key = key;
            e.value = value;
        }
    }
    if model.producer_name.is_empty() {
        model.producer_name = "curbfuse (burn-onnx)".into();
    }
    model.doc_string = format!(
        "curbfuse {} model; inputs {:?}, output `logits` [batch, 2] = [negative, positive]",
        meta.branches,
        meta.branches.input_names()
    );
    model
        .write_to_bytes()
        .map_err(|e| export_err("serialize", e))
}

/// Reshape targets traced at batch 1 start with a literal 1; make that `-1` so the batch flows
/// through. Only shape constants consumed solely as Reshape targets are touched, and only when
/// they hold no `-1` already (so the element count decides the batch, which is exact for
/// `[1, k] → [-1, k]`).
fn fix_reshape_batch(graph: &mut onnx_ir::GraphProto) -> Result<()> {
    let mut uses: HashMap<String, (usize, usize)> = HashMap::new(); // name → (reshape-shape uses, all uses)
    for node in &graph.node {
        for (i, name) in node.input.iter().enumerate() {
            let e = uses.entry(name.clone()).or_default();
            e.1 += 1;
            if node.op_type == "Reshape" && i == 1 {
                e.0 += 1;
            }
        }
    }
    let only_reshape = |name: &str| uses.get(name).is_some_and(|(r, a)| *r > 0 && r == a);
    let patch = |t: &mut onnx_ir::TensorProto| -> bool {
        if t.data_type != ONNX_INT64 {
            return false;
        }
        if !t.int64_data.is_empty() {
            if t.int64_data.first() == Some(&1) && !t.int64_data.contains(&-1) {
                t.int64_data[0] = -1;
                return true;
            }
            return false;
        }
        let mut v: Vec<i64> = t
            .raw_data
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        if v.first() == Some(&1) && !v.contains(&-1) {
            v[0] = -1;
            let raw: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            t.raw_data = raw.into();
            return true;
        }
        false
    };
    let mut patched = 0usize;
    for t in graph.initializer.iter_mut() {
        if only_reshape(&t.name) && patch(t) {
            patched += 1;
        }
    }
    for node in graph.node.iter_mut().filter(|n| n.op_type == "Constant") {
        let Some(out) = node.output.first().cloned() else {
            continue;
        };
        if !only_reshape(&out) {
            continue;
        }
        for a in node.attribute.iter_mut().filter(|a| a.name == "value") {
            if let Some(t) = a.t.as_mut()
                && patch(t)
            {
                patched += 1;
            }
        }
    }
    let reshapes = graph.node.iter().filter(|n| n.op_type == "Reshape").count();
    if patched < reshapes {
        // A Reshape whose target we could not make batch-agnostic would silently pin batch 1.
        let known: HashSet<&str> = graph
            .initializer
            .iter()
            .map(|t| t.name.as_str())
            .chain(
                graph
                    .node
                    .iter()
                    .filter(|n| n.op_type == "Constant")
                    .filter_map(|n| n.output.first().map(String::as_str)),
            )
            .collect();
        for n in graph.node.iter().filter(|n| n.op_type == "Reshape") {
            if n.input.get(1).is_none_or(|s| !known.contains(s.as_str())) {
                return Err(export_err(
                    "patch",
                    format!(
                        "Reshape `{}` has a computed target shape; cannot make it batch-agnostic",
                        n.name
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::FusionNetConfig;

    fn tiny(b: Branches) -> FusionNet {
        FusionNetConfig::new()
            .with_branches(b)
            .with_conv_channels(vec![2, 3, 2, 2, 2])
            .with_ann_widths(vec![8, 4])
            .with_head_widths(vec![6])
            .init(&crate::default_device())
    }

    #[test]
    fn export_has_contract_names_symbolic_batch_and_metadata() -> Result<()> {
        for b in Branches::ALL {
            let net = tiny(b);
            let meta = ModelMeta::new("0.0.0", curb_data::Preprocess::default(), b, "r1");
            let ex = export_onnx(&net, &meta, &crate::default_device())?;
            let m = ModelProto::parse_from_bytes(&ex.bytes).map_err(|e| export_err("test", e))?;
            let g = m
                .graph
                .as_ref()
                .ok_or_else(|| export_err("test", "no graph"))?;
            let names: Vec<&str> = g.input.iter().map(|i| i.name.as_str()).collect();
            assert_eq!(names, meta.branches.input_names(), "{b}");
            assert_eq!(g.output[0].name, "logits");
            for vi in g.input.iter().chain(&g.output) {
                let d0 = &vi.type_.tensor_type().shape.dim[0];
                assert!(!d0.has_dim_value(), "{b}: {} dim 0 is fixed", vi.name);
            }
            assert!(g.value_info.is_empty());
            let keys: Vec<&str> = m.metadata_props.iter().map(|e| e.key.as_str()).collect();
            for k in curb_data::contract::KEYS {
                assert!(keys.contains(&k), "{b}: missing {k}");
            }
        }
        Ok(())
    }
}
