#!/usr/bin/env python3
"""onnxruntime latency on an exported curbfuse model, side by side with tract.

Measures what `curbfuse bench onnx --model` measures, with the same protocol: batch-1 latency
(median, p99; >= 300 runs or 3 s after 20 warm-up runs) and batch-32 throughput (>= 5 runs or
3 s), one intra-op thread by default, on pseudo-random inputs in [-1, 1].

With --curbfuse BIN it also runs `BIN bench onnx --model MODEL --threads T --json ...`,
alternating with onnxruntime for --rounds rounds in one sitting, both pinned to --cores (CPU 0
by default), or reads a tract result from --tract-json FILE; it prints medians and ranges and
the tract/onnxruntime ratios of the medians (latency ratio > 1 = tract slower). Build the
binary with --release: `bench onnx` says which build its figures come from.

Usage: python3 bench/ort_bench.py MODEL.onnx [--threads 1] [--rounds 3] [--cores 0]
       [--curbfuse target/release/curbfuse] [--tract-json FILE] [--json OUT]
"""
import argparse
import json
import os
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


def spread(values):
    """Median and range of a list of figures."""
    v = sorted(values)
    return {"median": v[len(v) // 2], "min": v[0], "max": v[-1]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--curbfuse", help="curbfuse binary: run its tract bench in the same sitting")
    ap.add_argument("--tract-json", help="a `curbfuse bench --json` result to compare with")
    ap.add_argument("--rounds", type=int, default=3, help="alternate tract and onnxruntime this often")
    ap.add_argument("--cores", default="0", help="pin both to these CPUs (comma-separated; '' = no pinning)")
    ap.add_argument("--json", help="write {onnxruntime, tract, ratios} here")
    a = ap.parse_args()

    cores = [int(c) for c in a.cores.split(",") if c.strip()]
    if cores and hasattr(os, "sched_setaffinity"):
        # Children (the curbfuse bench) inherit the affinity.
        os.sched_setaffinity(0, set(cores))

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])

    ort_runs, tract_runs = [], []
    for k in range(max(1, a.rounds)):
        if a.curbfuse:
            with tempfile.NamedTemporaryFile(suffix=".json") as f:
                subprocess.run(
                    [a.curbfuse, "bench", "onnx", "--model", a.model, "--threads", str(a.threads), "--json", f.name],
                    check=True,
                )
                tract_runs.append(json.load(open(f.name)))
        r = measure(sess)
        print(
            f"round {k + 1}: onnxruntime {ort.__version__} ({a.threads} thread(s)): batch 1 median "
            f"{r['batch1_median_ms']:.3f} ms, p99 {r['batch1_p99_ms']:.3f} ms; batch 32 {r['batch32_fps']:.1f} frames/s"
        )
        ort_runs.append(r)
    if not tract_runs and a.tract_json:
        tract_runs = [json.load(open(a.tract_json))]

    keys = ["batch1_median_ms", "batch1_p99_ms", "batch32_fps"]
    out = {
        "rounds": len(ort_runs),
        "cores": cores,
        "threads": a.threads,
        "onnxruntime": {k: spread([r[k] for r in ort_runs]) for k in keys},
    }
    o = out["onnxruntime"]
    print(
        f"onnxruntime, {len(ort_runs)} round(s), median (range): batch 1 {o['batch1_median_ms']['median']:.3f} ms "
        f"({o['batch1_median_ms']['min']:.3f}-{o['batch1_median_ms']['max']:.3f}); batch 32 "
        f"{o['batch32_fps']['median']:.1f} ({o['batch32_fps']['min']:.1f}-{o['batch32_fps']['max']:.1f}) frames/s"
    )
    if tract_runs:
        tkeys = keys + [k for k in ("batch1_symbolic_median_ms", "batch32_plan_fps") if k in tract_runs[0]]
        t = {k: spread([r[k] for r in tract_runs]) for k in tkeys}
        t["profile"] = tract_runs[0].get("profile", "unknown")
        out["tract"] = t
        print(
            f"tract ({t['profile']} build), {len(tract_runs)} round(s), median (range): batch 1 "
            f"{t['batch1_median_ms']['median']:.3f} ms ({t['batch1_median_ms']['min']:.3f}-"
            f"{t['batch1_median_ms']['max']:.3f}); batch 32 {t['batch32_fps']['median']:.1f} "
            f"({t['batch32_fps']['min']:.1f}-{t['batch32_fps']['max']:.1f}) frames/s"
        )
        ratio = t["batch1_median_ms"]["median"] / o["batch1_median_ms"]["median"]
        fps_ratio = t["batch32_fps"]["median"] / o["batch32_fps"]["median"]
        print(
            f"tract/onnxruntime batch-1 latency ratio {ratio:.2f} (goal <= 1.0); "
            f"batch-32 throughput ratio {fps_ratio:.2f}"
        )
        out.update({"latency_ratio": ratio, "throughput_ratio": fps_ratio})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    sys.exit(main())
