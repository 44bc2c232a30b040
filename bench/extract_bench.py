#!/usr/bin/env python3
"""ghlog extract benchmark: ghlog against the Python extractor (python_extract.py), side by side
in one run, on generated 640x480 logs (1000 JPEG frames, and raw rgb8 frames). Reports frames/s,
MB/s of log read, CPU time and peak RSS of each run, and the ratio.

usage: python bench/extract_bench.py [--frames 1000] [--raw-frames 1000] [--repeat 3] [--work DIR]
Run it through scripts/bench.sh extract, which builds the release binaries first.
"""
import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release"


def measured(cmd, env=None, stdout=None):
    """Runs cmd in a fresh child of a fresh interpreter so that peak RSS is that of cmd alone;
    its stdout goes to the file `stdout` when given."""
    sink = "subprocess.DEVNULL" if stdout is None else f"open({str(stdout)!r}, 'wb')"
    probe = (
        "import resource, subprocess, sys, time, json\n"
        f"t = time.perf_counter(); r = subprocess.run(sys.argv[1:], stdout={sink})\n"
        "wall = time.perf_counter() - t\n"
        "u = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
        "print(json.dumps({'rc': r.returncode, 'wall': wall, 'cpu': u.ru_utime + u.ru_stime, 'rss_kb': u.ru_maxrss}))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe, *map(str, cmd)], capture_output=True, text=True, check=True,
                         env=env)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if res["rc"] != 0:
        raise SystemExit(f"{cmd} exited {res['rc']}")
    return res


def generate(work, frames, encoding, name):
    log = work / name
    if not log.exists():
        tmp = work / f"gen-{encoding}"
        shutil.rmtree(tmp, ignore_errors=True)
        subprocess.run([BIN / "ghlog-fixtures", "--out", tmp, "--frames", str(frames), "--width", "640",
                        "--height", "480", "--encoding", encoding, "--uncompressed"], check=True,
                       stdout=subprocess.DEVNULL)
        (tmp / f"greenhouse_ros2_{encoding}.mcap").rename(log)
        shutil.rmtree(tmp)
    return log


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--raw-frames", type=int, default=300)
    ap.add_argument("--long-frames", type=int, default=4000,
                    help="a longer JPEG log, to show that peak RSS does not grow with log length")
    ap.add_argument("--repeat", type=int, default=3, help="ghlog runs per case (the median is reported)")
    ap.add_argument("--python-repeat", type=int, default=1, help="Python runs per case (slow: 1 by default)")
    ap.add_argument("--work", type=Path, default=ROOT / "target" / "bench-extract")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    jpeg = generate(args.work, args.frames, "jpeg", f"jpeg_{args.frames}.mcap")
    raw = generate(args.work, args.raw_frames, "rgb8", f"rgb8_{args.raw_frames}.mcap")
    long = generate(args.work, args.long_frames, "jpeg", f"jpeg_{args.long_frames}.mcap")
    py = [sys.executable, ROOT / "bench" / "python_extract.py"]
    # (label, log, frames, ghlog format, python format)
    cases = [
        ("jpeg log, keep", jpeg, args.frames, "keep", "keep"),
        ("jpeg log, png (Pillow zlib 6)", jpeg, args.frames, "png", "png"),
        ("jpeg log, png (Pillow zlib 1)", jpeg, args.frames, "png", "png-fast"),
        ("rgb8 log, png (Pillow zlib 1)", raw, args.raw_frames, "png", "png-fast"),
        ("long jpeg log, keep", long, args.long_frames, "keep", "keep"),
    ]
    out = args.work / "out"
    rows = []
    # The disk's own speed on this machine: copying the JPEG log.
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    cp = measured(["cp", jpeg, out / "copy.mcap"])
    print(json.dumps({"case": "cp of the jpeg log", "mb_s": round(jpeg.stat().st_size / 1e6 / cp["wall"], 1)}))
    for label, log, frames, fmt, pyfmt in cases:
        size_mb = log.stat().st_size / 1e6
        best = {}
        for tool in ("ghlog", "python"):
            runs = []
            for _ in range(args.repeat if tool == "ghlog" else args.python_repeat):
                shutil.rmtree(out, ignore_errors=True)
                if tool == "ghlog":
                    cmd = [BIN / "ghlog", "extract", log, "-o", out, "--format", fmt]
                else:
                    cmd = [*py, log, out, pyfmt]
                runs.append(measured(cmd))
                n = sum(1 for _ in out.rglob("*") if _.is_file() and _.name != "manifest.jsonl")
                if n != frames:
                    raise SystemExit(f"{tool} {label}: wrote {n} files, expected {frames}")
            runs.sort(key=lambda r: r["wall"])
            best[tool] = runs[len(runs) // 2]  # median
        g, p = best["ghlog"], best["python"]
        rows.append({
            "case": label, "frames": frames, "log_mb": round(size_mb, 1),
            "ghlog_fps": round(frames / g["wall"], 1), "python_fps": round(frames / p["wall"], 1),
            "speedup": round(p["wall"] / g["wall"], 2),
            "ghlog_mb_s": round(size_mb / g["wall"], 1), "python_mb_s": round(size_mb / p["wall"], 1),
            "ghlog_cpu_s": round(g["cpu"], 2), "ghlog_wall_s": round(g["wall"], 2),
            "ghlog_rss_mb": round(g["rss_kb"] / 1024, 1), "python_rss_mb": round(p["rss_kb"] / 1024, 1),
        })
        print(json.dumps(rows[-1]), flush=True)
    shutil.rmtree(out, ignore_errors=True)
    print()
    print("| case | frames | log MB | ghlog frames/s | Python frames/s | speedup | ghlog MB/s | ghlog CPU s / wall s | ghlog peak RSS MB | Python peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['frames']} | {r['log_mb']} | {r['ghlog_fps']} | {r['python_fps']} | {r['speedup']}x | "
              f"{r['ghlog_mb_s']} | {r['ghlog_cpu_s']} / {r['ghlog_wall_s']} | {r['ghlog_rss_mb']} | {r['python_rss_mb']} |")


if __name__ == "__main__":
    main()
