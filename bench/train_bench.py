#!/usr/bin/env python3
"""Training benchmark (docs/benchmarks.md): `ghlog train` against the real PyTorch training
step, side by side in one run, rounds alternating. The same step everywhere: ESPNetv2 s=2.0 in
MS2PL's layout with the auxiliary decoder, 3 classes, the paper's L_rect loss, Adam, batch 8,
480x256, on the CPU with the same threads.

- PyTorch: `bench/torch_train_reference.py` (the authors' own model code, imported from a
  checkout of ShigemichiMatsuzaki/EdgeNets given with `--edgenets`; median step time).
- ghlog: `ghlog train` (libtorch, in its trainer process), on frames and pseudo-labels the project generates (the three test models on a synthetic
  greenhouse log), `--rounds 1 --epochs E`; the figure is the last epoch's (the first ones warm
  up) training time per image, data waiting included, checkpoint excluded; with where the
  time goes and the batch loader's own images/s (it runs on a thread beside the step).

Each setting's figure is the median over `--repeat` rounds; the ratio is PyTorch's ms/image
over ghlog's (>= 1 is faster than PyTorch).

usage: train_bench.py [--frames 32] [--epochs 3] [--repeat 3] [--threads 2]
                      [--edgenets DIR] [--device cpu] [--ref-steps 6] [--ref-warmup 4]
                      [--bin DIR] [--python EXE]

`--bin` is where ghlog's executables are (default target/release); `--python` the Python with
PyTorch for the reference (default the checkout's .venv with .torch on its path; on a GPU node
from `scripts/device-check.sh --bundle`, the node's own `python3`).
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV_PYTHON = ROOT / ".venv" / "bin" / "python"


def ghlog_train(ds: Path, work: Path, a) -> dict:
    out = work / "train"
    subprocess.run(["rm", "-rf", str(out)], check=True)
    cmd = [str(a.bin / "ghlog"), "train", str(ds), "-o", str(out), "--rounds", "1", "--epochs",
           str(a.epochs), "--batch", "8", "--input", "480x256", "--scale", "2.0",
           "--threads", str(a.threads), "--device", a.device]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, _, usage = os.wait4(p.pid, 0)
    err = p.stderr.read().decode()
    p.stdout.close()
    p.stderr.close()
    report = out / "train.json"
    if not report.exists():
        raise SystemExit(f"{' '.join(cmd)}:\n{err}")
    e = json.loads(report.read_text())["history"][-1]
    t = e["seconds"] - e["checkpoint_seconds"]
    return {
        "ms": 1e3 * t / e["images"],
        "forward": e["forward_seconds"] / t,
        "backward": e["backward_seconds"] / t,
        "loss": e["loss_seconds"] / t,
        "adam": e["step_seconds"] / t,
        "wait": e["data_seconds"] / t,
        "loader": e["images"] / max(e.get("loader_seconds", 0.0), 1e-9),
        # The parent's peak; the trainer process is its child (ru_maxrss of RUSAGE_CHILDREN
        # covers the largest of them).
        "rss": usage.ru_maxrss / 1024.0,
    }


def pytorch(a) -> dict:
    cmd = [a.python, str(ROOT / "bench" / "torch_train_reference.py"),
           "--edgenets", a.edgenets, "--steps", str(a.ref_steps), "--warmup", str(a.ref_warmup),
           "--threads", str(a.threads),
           "--device", a.device, "--json"]
    env = dict(os.environ)
    if a.python == str(VENV_PYTHON):
        env["PYTHONPATH"] = str(ROOT / ".torch")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}:\n{p.stderr}")
    r = json.loads(p.stdout.strip().splitlines()[-1])
    return {"ms": r["ms_per_image"], "torch": r["torch"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--edgenets", help="a checkout of ShigemichiMatsuzaki/EdgeNets (the PyTorch reference)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--ref-steps", type=int, default=6, help="timed PyTorch steps (median)")
    ap.add_argument("--ref-warmup", type=int, default=4, help="untimed PyTorch steps first")
    ap.add_argument("--bin", type=Path, default=ROOT / "target" / "release")
    ap.add_argument("--python", default=str(VENV_PYTHON))
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ghlog-train-bench-"))
    subprocess.run([str(a.bin / "ghlog-fixtures"), "--out", str(work / "logs"), "--frames",
                    str(a.frames), "--width", "640", "--height", "480", "--encoding", "jpeg"],
                   check=True, capture_output=True)
    log = work / "logs" / "greenhouse_ros2_jpeg.mcap"
    ds = work / "ds"
    subprocess.run([str(a.bin / "ghlog"), "pseudolabel", str(log), "--models",
                    str(work / "logs" / "models" / "models.json"), "-o",
                    str(work / "p.mcap"), "--export", str(ds)], check=True, capture_output=True)
    settings = (["pytorch"] if a.edgenets else []) + ["ghlog"]
    runs = {s: [] for s in settings}
    for r in range(a.repeat):
        for s in settings:
            runs[s].append(pytorch(a) if s == "pytorch" else ghlog_train(ds, work, a))
            print(f"round {r + 1} {s}: {runs[s][-1]['ms']:.0f} ms/image", flush=True)
    med = {s: statistics.median(x["ms"] for x in runs[s]) for s in settings}
    print(f"\n{a.frames} frames 640x480, input 480x256, batch 8, ESPNetv2 s=2.0 + aux, L_rect, "
          f"Adam; {a.device}, threads {a.threads}; median of {a.repeat} rounds")
    print("| implementation | ms per image (rounds) | images/s | vs PyTorch | forward | backward "
          "| loss | Adam | waiting for data | loader alone | peak RSS |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for s in settings:
        ms = med[s]
        rounds = ", ".join(f"{x['ms']:.0f}" for x in runs[s])
        ratio = f"{med['pytorch'] / ms:.2f}" if "pytorch" in med else "-"
        if s == "pytorch":
            print(f"| PyTorch {runs[s][0]['torch']} | {ms:.0f} ({rounds}) | {1e3 / ms:.2f} | 1.00 "
                  "| | | | | | | |")
            continue
        x = min(runs[s], key=lambda v: abs(v["ms"] - ms))
        pct = lambda k: f"{100 * x[k]:.1f}%"  # noqa: E731
        print(f"| ghlog train | {ms:.0f} ({rounds}) | {1e3 / ms:.2f} | {ratio} "
              f"| {pct('forward')} | {pct('backward')} | {pct('loss')} | {pct('adam')} "
              f"| {pct('wait')} | {x['loader']:.1f} images/s | {x['rss']:.0f} MiB |")


if __name__ == "__main__":
    main()
