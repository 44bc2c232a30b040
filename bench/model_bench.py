#!/usr/bin/env python3
"""Model benchmark (docs/benchmarks.md): pure inference ms/frame of each real source model,
exported by `ghlog model import`, in ONNX Runtime at 1 and 2 intra-op threads, ghlog (Rust,
`infer_loop`: one global thread pool, spinning off) against the same ONNX file run by the
`onnxruntime` Python package (the same 1.32.0 wheel, one session per model, spinning off),
side by side in one run, with each model's multiply-adds per frame.

usage: model_bench.py [--frames N] [--repeat R] [--shared-models DIR]
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / ".ort"))
import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402


def python_ms(model: Path, width: int, height: int, threads: int, frames: int) -> float:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    s = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(1).standard_normal((1, 3, height, width), dtype=np.float32)
    s.run(["logits"], {"input": x})  # warm-up, not timed
    t = time.perf_counter()
    for _ in range(frames):
        s.run(["logits"], {"input": x})
    return (time.perf_counter() - t) * 1e3 / frames


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shared-models", type=Path, default=ROOT.parent / "shared" / "models")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ghlog-model-bench-"))
    imp = subprocess.run(["bash", ROOT / "scripts" / "import-real-models.sh", a.shared_models, work],
                         check=True, capture_output=True, text=True)
    macs = {}
    for line in imp.stderr.splitlines():
        m = re.search(r"wrote .*/(\w+)\.onnx \(.*?, (\d+)x(\d+), .*?([\d.]+) G multiply-adds", line)
        if m:
            macs[m.group(1)] = (float(m.group(4)), int(m.group(2)), int(m.group(3)))
    config = work / "models.json"
    loop = ROOT / "target" / "release" / "examples" / "infer_loop"
    rust = {t: {k: [] for k in macs} for t in (1, 2)}
    py = {t: {k: [] for k in macs} for t in (1, 2)}
    for r in range(a.repeat):
        for t in (1, 2):
            out = subprocess.run([loop, config, str(a.frames), "1", str(t)], check=True,
                                 capture_output=True, text=True).stdout
            j = json.loads(out.strip().splitlines()[-1])
            for name, ms in zip(j["models"], j["ms_per_frame"]):
                rust[t][name].append(ms)
            for name, (_, w, h) in macs.items():
                py[t][name].append(python_ms(work / f"{name}.onnx", w, h, t, a.frames))
        print(f"run {r + 1}/{a.repeat} done", file=sys.stderr)
    print(f"{a.frames} frames per model per run, median of {a.repeat} runs, ms/frame "
          f"(onnxruntime {ort.__version__}, {os.cpu_count()} cores)\n")
    print("| model | input | G multiply-adds | ghlog 1 thread | Python 1 thread | ghlog 2 threads "
          "| Python 2 threads | 1 -> 2 threads |")
    print("|---|---|---|---|---|---|---|---|")
    for name, (g, w, h) in macs.items():
        r1, p1 = statistics.median(rust[1][name]), statistics.median(py[1][name])
        r2, p2 = statistics.median(rust[2][name]), statistics.median(py[2][name])
        print(f"| {name} | {w}x{h} | {g:.3f} | {r1:.1f} | {p1:.1f} | {r2:.1f} | {p2:.1f} "
              f"| {r1 / r2:.2f}x |")
    tot = {t: sum(statistics.median(rust[t][n]) for n in macs) for t in (1, 2)}
    ptot = {t: sum(statistics.median(py[t][n]) for n in macs) for t in (1, 2)}
    print(f"| all three | | {sum(g for g, _, _ in macs.values()):.3f} | {tot[1]:.1f} | "
          f"{ptot[1]:.1f} | {tot[2]:.1f} | {ptot[2]:.1f} | {tot[1] / tot[2]:.2f}x |")
    print("\nraw:", json.dumps({"rust": rust, "python": py}))


if __name__ == "__main__":
    main()
