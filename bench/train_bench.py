#!/usr/bin/env python3
"""Training benchmark (docs/benchmarks.md): `ghlog train` step time per image on the CPU at
480x256, batch 8, on frames and pseudo-labels the project generates (the three test models on
a synthetic greenhouse log), with peak memory and where the time goes: the network's forward
and backward passes, the loss, the Adam step, batch preparation, checkpointing. Each setting
runs `--rounds 1 --epochs E`; figures are from the last epoch (the first one warms up).
Settings alternate in one run; each also runs with glibc's allocator told to keep freed memory
(`MALLOC_MMAP_THRESHOLD_` etc.), side by side, since the CPU backend allocates a buffer per op.

usage: train_bench.py [--frames N] [--epochs E] [--scales 2.0,0.5] [--repeat R] [--threads T]
"""
import argparse
import json
import os
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release"
KEEP = {
    "MALLOC_MMAP_THRESHOLD_": "33554432",
    "MALLOC_TRIM_THRESHOLD_": "4294967296",
    "MALLOC_TOP_PAD_": "268435456",
}


def train_once(ds: Path, work: Path, scale: str, epochs: int, threads: int, keep: bool):
    out = work / f"train-{scale}-{int(keep)}"
    if out.exists():
        subprocess.run(["rm", "-rf", str(out)], check=True)
    env = dict(os.environ)
    if keep:
        env.update(KEEP)
    cmd = [str(BIN / "ghlog"), "train", str(ds), "-o", str(out), "--rounds", "1", "--epochs",
           str(epochs), "--batch", "8", "--input", "480x256", "--scale", scale,
           "--threads", str(threads)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    _, _, usage = os.wait4(p.pid, 0)
    err = p.stderr.read().decode()
    p.stdout.close()
    p.stderr.close()
    report = json.loads((out / "train.json").read_text()) if (out / "train.json").exists() else None
    if report is None:
        raise SystemExit(f"{cmd}: {err}")
    e = report["history"][-1]
    return e, usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--scales", default="2.0")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ghlog-train-bench-"))
    subprocess.run([str(BIN / "ghlog-fixtures"), "--out", str(work / "logs"), "--frames",
                    str(a.frames), "--width", "640", "--height", "480", "--encoding", "jpeg"],
                   check=True, capture_output=True)
    log = work / "logs" / "greenhouse_ros2_jpeg.mcap"
    ds = work / "ds"
    subprocess.run([str(BIN / "ghlog"), "pseudolabel", str(log), "--models",
                    str(work / "logs" / "models" / "models.json"), "-o",
                    str(work / "p.mcap"), "--export", str(ds)], check=True, capture_output=True)
    print(f"{a.frames} frames 640x480, input 480x256, batch 8, last of {a.epochs} epochs, "
          f"threads {a.threads or os.cpu_count()}")
    print("| scale | allocator | ms/image | images/s | forward | backward | loss | Adam step "
          "| batches | checkpoint | outside fwd/bwd | peak RSS |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for _ in range(a.repeat):
        for scale in a.scales.split(","):
            rates = {}
            for keep in (False, True):
                e, rss = train_once(ds, work, scale, a.epochs, a.threads, keep)
                t = e["seconds"]
                share = lambda k: f"{100.0 * e[k] / t:.1f}%"  # noqa: E731
                outside = t - e["forward_seconds"] - e["backward_seconds"]
                rates[keep] = e["images"] / t
                print(f"| {scale} | {'glibc, keep freed' if keep else 'glibc default'} "
                      f"| {1e3 * t / e['images']:.0f} | {e['images'] / t:.2f} "
                      f"| {share('forward_seconds')} | {share('backward_seconds')} "
                      f"| {share('loss_seconds')} | {share('step_seconds')} "
                      f"| {share('data_seconds')} | {share('checkpoint_seconds')} "
                      f"| {100.0 * outside / t:.1f}% | {rss:.0f} MiB |")
            print(f"<!-- scale {scale}: keep-freed / default = {rates[True] / rates[False]:.2f}x -->")


if __name__ == "__main__":
    main()
