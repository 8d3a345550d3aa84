#!/usr/bin/env python3
"""onnxruntime latency on an exported curbfuse model, side by side with tract.

Measures what `curbfuse bench onnx --model` measures, with the same protocol: batch-1 latency
(median, p99; >= 300 runs or 3 s after 20 warm-up runs) and batch-32 throughput (>= 5 runs or
3 s), one intra-op thread by default, on pseudo-random inputs in [-1, 1].

With --curbfuse BIN it also runs `BIN bench onnx --model MODEL --threads T --json ...` in the same
run, or reads a tract result from --tract-json FILE, and prints the tract/onnxruntime ratio
(latency ratio > 1 = tract slower).

Usage: python3 bench/ort_bench.py MODEL.onnx [--threads 1] [--curbfuse target/release/curbfuse]
       [--tract-json FILE] [--json OUT]
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort

SHAPES = {"image": [1, 225, 225], "leddar": [16]}


def feeds(sess, n, rng):
    return {
        i.name: rng.uniform(-1, 1, size=[n] + SHAPES[i.name]).astype(np.float32)
        for i in sess.get_inputs()
    }


def measure(sess):
    rng = np.random.default_rng(7)
    one = feeds(sess, 1, rng)
    for _ in range(20):
        sess.run(["logits"], one)
    ms = []
    start = time.perf_counter()
    while len(ms) < 300 or (time.perf_counter() - start < 3 and len(ms) < 5000):
        t = time.perf_counter()
        sess.run(["logits"], one)
        ms.append((time.perf_counter() - t) * 1e3)
    ms.sort()
    b32 = feeds(sess, 32, rng)
    sess.run(["logits"], b32)
    runs, start = 0, time.perf_counter()
    while runs < 5 or time.perf_counter() - start < 3:
        sess.run(["logits"], b32)
        runs += 1
    fps = runs * 32 / (time.perf_counter() - start)
    pct = lambda q: ms[min(len(ms) - 1, round((len(ms) - 1) * q))]
    return {"batch1_median_ms": pct(0.5), "batch1_p99_ms": pct(0.99), "batch32_fps": fps}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--curbfuse", help="curbfuse binary: run its tract bench in the same run")
    ap.add_argument("--tract-json", help="a `curbfuse bench --json` result to compare with")
    ap.add_argument("--json", help="write {ort, tract, ratio} here")
    a = ap.parse_args()

    tract = None
    if a.curbfuse:
        with tempfile.NamedTemporaryFile(suffix=".json") as f:
            subprocess.run(
                [a.curbfuse, "bench", "onnx", "--model", a.model, "--threads", str(a.threads), "--json", f.name],
                check=True,
            )
            tract = json.load(open(f.name))
    elif a.tract_json:
        tract = json.load(open(a.tract_json))

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])
    r = measure(sess)
    r["threads"] = a.threads
    print(
        f"onnxruntime {ort.__version__} ({a.threads} thread(s)): batch 1 median {r['batch1_median_ms']:.3f} ms, "
        f"p99 {r['batch1_p99_ms']:.3f} ms; batch 32 {r['batch32_fps']:.1f} frames/s"
    )
    out = {"onnxruntime": r}
    if tract:
        ratio = tract["batch1_median_ms"] / r["batch1_median_ms"]
        fps_ratio = tract["batch32_fps"] / r["batch32_fps"]
        print(
            f"tract ({tract['threads']} thread(s)): batch 1 median {tract['batch1_median_ms']:.3f} ms, "
            f"p99 {tract['batch1_p99_ms']:.3f} ms; batch 32 {tract['batch32_fps']:.1f} frames/s"
        )
        print(
            f"tract/onnxruntime batch-1 latency ratio {ratio:.2f} (goal <= 1.0); "
            f"batch-32 throughput ratio {fps_ratio:.2f}"
        )
        out.update({"tract": tract, "latency_ratio": ratio, "throughput_ratio": fps_ratio})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    sys.exit(main())
