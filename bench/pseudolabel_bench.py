#!/usr/bin/env python3
"""ghlog pseudolabel benchmark, side by side in one run on the same machine:

1. pure inference: the sessions of the same models run in a loop on tensors prepared once, in
   every runtime set-up tried (`--setups`): Python's onnxruntime with one global pool and its
   default spinning (`py:global-spin`), a pool per session with and without spinning
   (`py:session-spin`, `py:session-nospin`, bench/pure_ort_loop.py), and ghlog's own set-up
   (`infer_loop` example: one global pool, spinning off `rs:nospin` or on `rs:spin`); the
   reference is the best of them (highest median);
2. `ghlog pseudolabel` end to end (read, decode, preprocess, infer, fuse, colourise, write),
   as shipped (ONNX Runtime's threads not spinning) and with `GHLOG_ORT_SPIN=1` (spinning);
3. the Python pipeline doing the same job (bench/python_pseudolabel.py: mcap + onnxruntime +
   numpy + Pillow);
4. peak RSS of ghlog on a log `--long` times longer.

Models: the bench models of ghlog-fixtures (`--bench-models`): the colour classifiers with a
dense convolution trunk, at the real models' input sizes (CamVid 480x360, Cityscapes 512x256,
Forest 480x288). Frames: generated 640x480 JPEG greenhouse logs. Frames/s of ghlog and Python are
whole-process wall time (start-up included); the pure loop excludes session creation and one
warm-up run. ghlog's rate once running (its report's `steady_frames_per_s`: the frames after the
first over the time from the first one written to the last) leaves out its start-up alike, and
both ratios are printed.

usage: python bench/pseudolabel_bench.py [--frames 300] [--long 3] [--repeat 4] [--work DIR]
Run it through scripts/bench.sh pseudolabel, which builds the release binaries first.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from extract_bench import BIN, ROOT, measured  # noqa: E402

EXAMPLE = ROOT / "target" / "release" / "examples" / "infer_loop"
SETUPS = ["py:global-spin", "py:session-spin", "py:session-nospin", "rs:nospin", "rs:spin"]


def pure_loop(setup, models, frames, threads):
    """Frames/s of one pure inference loop in `setup`."""
    kind, name = setup.split(":")
    env = dict(os.environ)
    if kind == "py":
        cmd = [sys.executable, ROOT / "bench" / "pure_ort_loop.py", models, "--setup", name,
               "--frames", str(frames), "--threads", str(threads)]
    else:
        cmd = [EXAMPLE, models, str(frames), "1", str(threads)]
        env["GHLOG_ORT_SPIN"] = "1" if name == "spin" else "0"
    r = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
    return json.loads(r.stdout)["fps"]


def generate(work, frames):
    out = work / f"gen-{frames}"
    log = out / "greenhouse_ros2_jpeg.mcap"
    if not log.exists():
        subprocess.run([BIN / "ghlog-fixtures", "--out", out, "--frames", str(frames), "--width", "640",
                        "--height", "480", "--encoding", "jpeg", "--bench-models"], check=True,
                       stdout=subprocess.DEVNULL)
    return log, out / "bench-models" / "models.json", out / "labels"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--long", type=int, default=3, help="the RSS log is this many times longer")
    ap.add_argument("--repeat", type=int, default=4, help="runs of the pure loop and of ghlog, alternating (median)")
    ap.add_argument("--python-repeat", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0, help="ONNX Runtime threads (0: one per core)")
    ap.add_argument("--work", type=Path, default=ROOT / "target" / "bench-pseudolabel")
    ap.add_argument("--models", type=Path, help="a models config to use instead of the bench models "
                    "(e.g. models/real/models.json from scripts/import-real-models.sh)")
    ap.add_argument("--setups", default=",".join(SETUPS),
                    help="pure-loop set-ups to run each round (comma-separated)")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    log, models, labels = generate(a.work, a.frames)
    long_log, _, _ = generate(a.work, a.frames * a.long)
    if a.models:
        models = a.models.resolve()
    # The onnxruntime wheel of the set-up step, for the Python pipeline.
    os.environ["PYTHONPATH"] = str(ROOT / ".ort")
    out = a.work / "out.pseudo.mcap"
    setups = a.setups.split(",")
    pure = {k: [] for k in setups}
    ghlog, ghlog_spin, python = [], [], []
    for i in range(a.repeat):
        # Everything once per round, the order rotated so no set-up always runs first.
        jobs = [("pure", k) for k in setups] + [("ghlog", "0"), ("ghlog", "1")]
        jobs = jobs[i % len(jobs):] + jobs[:i % len(jobs)]
        for kind, what in jobs:
            if kind == "pure":
                pure[what].append(pure_loop(what, models, a.frames, a.threads))
                continue
            report = a.work / "report.json"
            m = measured([BIN / "ghlog", "pseudolabel", log, "--models", models, "-o", out, "--overwrite",
                          "--threads", str(a.threads), "-q", "--json"], env={**os.environ, "GHLOG_ORT_SPIN": what},
                         stdout=report)
            m["fps"] = a.frames / m["wall"]
            m["steady_fps"] = json.loads(report.read_text())["steady_frames_per_s"]
            (ghlog if what == "0" else ghlog_spin).append(m)
    for _ in range(a.python_repeat):
        m = measured([sys.executable, ROOT / "bench" / "python_pseudolabel.py", log, models, a.work / "py.mcap",
                      "--threads", str(a.threads)])
        m["fps"] = a.frames / m["wall"]
        python.append(m)
    long_run = measured([BIN / "ghlog", "pseudolabel", long_log, "--models", models, "-o",
                         a.work / "long.pseudo.mcap", "--overwrite", "--threads", str(a.threads)])
    macs_file = models.parent / "macs.json"
    macs = json.loads(macs_file.read_text()) if macs_file.exists() else {}
    score = subprocess.run([BIN / "ghlog", "score", "--gt", labels,
                            "--pred", f"ghlog={out}:/camera/image_raw/pseudolabel",
                            "--pred", f"python={a.work / 'py.mcap'}:/camera/image_raw/pseudolabel"],
                           capture_output=True, text=True)
    medians = {k: statistics.median(v) for k, v in pure.items()}
    best = max(medians, key=medians.get)
    pure_fps = medians[best]
    g = statistics.median(x["fps"] for x in ghlog)
    gs = statistics.median(x["fps"] for x in ghlog_spin)
    g_steady = statistics.median(x["steady_fps"] for x in ghlog)
    gs_steady = statistics.median(x["steady_fps"] for x in ghlog_spin)
    p = statistics.median(x["fps"] for x in python)
    g_rss = max(x["rss_kb"] for x in ghlog) / 1024
    result = {
        "frames": a.frames, "models_gmacs_per_frame": {k: v / 1e9 for k, v in macs.items()},
        "pure_inference_fps": pure, "pure_medians": medians, "best_pure": best,
        "ghlog_fps": [x["fps"] for x in ghlog], "ghlog_spin_fps": [x["fps"] for x in ghlog_spin],
        "python_fps": [x["fps"] for x in python],
        "ghlog_steady_fps": [x["steady_fps"] for x in ghlog],
        "ghlog_spin_steady_fps": [x["steady_fps"] for x in ghlog_spin],
        "ghlog_vs_pure": g / pure_fps, "ghlog_spin_vs_pure": gs / pure_fps, "ghlog_vs_python": g / p,
        "ghlog_steady_vs_pure": g_steady / pure_fps, "ghlog_spin_steady_vs_pure": gs_steady / pure_fps,
        "ghlog_cpu_s": [x["cpu"] for x in ghlog], "ghlog_spin_cpu_s": [x["cpu"] for x in ghlog_spin], "python_cpu_s": [x["cpu"] for x in python],
        "rss_mb": {f"ghlog {a.frames} frames": g_rss, f"ghlog {a.frames * a.long} frames": long_run["rss_kb"] / 1024,
                   f"python {a.frames} frames": max(x["rss_kb"] for x in python) / 1024},
    }
    print(json.dumps(result, indent=2))
    for k, v in medians.items():
        print(f"pure {k}: median {v:.2f} frames/s of {', '.join(f'{x:.2f}' for x in pure[k])}")
    print(f"\nghlog {g:.2f} frames/s = {100 * g / pure_fps:.1f}% of the best pure loop ({best}, {pure_fps:.2f} frames/s), "
          f"{g / p:.2f}x the Python pipeline ({p:.2f} frames/s); with GHLOG_ORT_SPIN=1 {gs:.2f} = {100 * gs / pure_fps:.1f}%")
    print(f"once running (start-up and the end left out, as the pure loop leaves out its sessions' creation "
          f"and first run): ghlog {g_steady:.2f} frames/s = {100 * g_steady / pure_fps:.1f}% of the best pure loop; "
          f"with GHLOG_ORT_SPIN=1 {gs_steady:.2f} = {100 * gs_steady / pure_fps:.1f}%")
    print(f"peak RSS: ghlog {g_rss:.0f} MB ({a.frames} frames), {long_run['rss_kb'] / 1024:.0f} MB "
          f"({a.frames * a.long} frames); python {result['rss_mb'][f'python {a.frames} frames']:.0f} MB")
    print(score.stdout)


if __name__ == "__main__":
    main()
