#!/usr/bin/env python3
"""Check an exported curbfuse model with the tools every device team has.

1. onnx.checker.check_model(full_check=True) (also runs ONNX shape inference);
2. the model I/O contract as seen from onnx: input names/shapes, output `logits` [batch, 2],
   the metadata_props keys;
3. onnxruntime's logits against tract's from a dump written by
   `curbfuse predict --model M.onnx --data DIR --dump FILE` (preprocessed inputs + tract logits):
   max |ort - tract| <= --tol (default 1e-4), run once as a whole batch (symbolic batch axis) and
   frame by frame (batch 1).

Usage: python3 ci/onnx_check.py MODEL.onnx DUMP.json [--tol 1e-4]
Exit 0 when every check passes, 1 otherwise.
"""
import argparse
import json
import sys

import numpy as np
import onnx
import onnxruntime as ort

KEYS = [
    "curbfuse_version",
    "dataset_spec_version",
    "model_io_version",
    "class_names",
    "image_preprocessing",
    "leddar_preprocessing",
    "preprocess_version",
    "branches",
    "run_id",
    "decision_threshold",
]
SHAPES = {"image": [1, 225, 225], "leddar": [16]}


def fail(msg):
    print(f"onnx_check: FAIL: {msg}")
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("dump")
    ap.add_argument("--tol", type=float, default=1e-4)
    a = ap.parse_args()

    model = onnx.load(a.model)
    onnx.checker.check_model(model, full_check=True)
    print(f"onnx_check: onnx.checker (full_check) ok, opset {model.opset_import[0].version}, ir {model.ir_version}")

    meta = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in KEYS if k not in meta]
    if missing:
        fail(f"metadata_props lacks {missing}")
    branches = meta["branches"]
    want_inputs = {"fusion": ["image", "leddar"], "camera": ["image"], "leddar": ["leddar"]}[branches]
    inits = {i.name for i in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in inits]
    if [i.name for i in inputs] != want_inputs:
        fail(f"inputs {[i.name for i in inputs]}, expected {want_inputs}")
    for i in inputs:
        dims = i.type.tensor_type.shape.dim
        if dims[0].dim_param != "batch":
            fail(f"input {i.name}: dim 0 is not the symbol `batch`")
        if [d.dim_value for d in dims[1:]] != SHAPES[i.name]:
            fail(f"input {i.name}: shape {[d.dim_value for d in dims[1:]]}, expected {SHAPES[i.name]}")
    outs = [o.name for o in model.graph.output]
    if outs != ["logits"]:
        fail(f"outputs {outs}, expected ['logits']")
    print(f"onnx_check: contract ok ({branches}; inputs {want_inputs}; metadata {len(meta)} keys)")

    with open(a.dump) as f:
        dump = json.load(f)
    n = int(dump["batch"])
    feeds = {}
    for name in want_inputs:
        v = np.asarray(dump[name], dtype=np.float32)
        feeds[name] = v.reshape([n] + SHAPES[name])
    tract = np.asarray(dump["logits"], dtype=np.float32).reshape(n, 2)

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])
    whole = sess.run(["logits"], feeds)[0]
    single = np.concatenate(
        [sess.run(["logits"], {k: v[i : i + 1] for k, v in feeds.items()})[0] for i in range(n)]
    )
    d_whole = float(np.max(np.abs(whole - tract)))
    d_single = float(np.max(np.abs(single - tract)))
    print(
        f"onnx_check: onnxruntime {ort.__version__} vs tract on {n} frames: "
        f"max |diff| batch {n}: {d_whole:.2e}, batch 1: {d_single:.2e} (tol {a.tol:g})"
    )
    if not (d_whole <= a.tol and d_single <= a.tol):
        fail("onnxruntime and tract disagree")
    print("onnx_check: ok")


if __name__ == "__main__":
    main()
