#!/usr/bin/env python3
"""Fleet benchmark (docs/benchmarks.md): `ghlog pseudolabel` over a manifest of generated logs
(the bench models: dense convolutions at the real models' input sizes), run (1) by one process,
(2) as W shards in parallel plain processes, (3) as W Ray task slots (examples/fleet/ray_driver.py
on a loopback cluster), for W = 1, 2, 4 on this machine; and the per-task overhead Ray adds
(tasks that run `true`, against running `true` directly).

usage: fleet_bench.py [--logs N] [--frames F] [--tasks T]
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release"
PY = ROOT / ".venv" / "bin" / "python"
DRIVER = ROOT / "examples" / "fleet" / "ray_driver.py"


def run(cmd, **kw):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if p.returncode != 0:
        raise SystemExit(f"{cmd} exited {p.returncode}:\n{p.stderr[-3000:]}\n{p.stdout[-3000:]}")
    return p


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", type=int, default=8)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--tasks", type=int, default=40)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ghlog-fleet-bench-"))
    logs = work / "logs"
    logs.mkdir()
    for k in range(a.logs):
        g = work / f"g{k}"
        run([BIN / "ghlog-fixtures", "--out", g, "--frames", a.frames, "--width", "640",
             "--height", "480", "--seed", 10 + k, "--bench-models"])
        shutil.move(str(g / "greenhouse_ros2_jpeg.mcap"), str(logs / f"log{k}.mcap"))
    models = work / "g0" / "bench-models" / "models.json"
    frames = a.logs * a.frames

    def fresh_plan(tag: str) -> Path:
        m = work / f"{tag}.jsonl"
        run([BIN / "ghlog", "plan", logs, "-o", m, "--out-dir", work / f"out-{tag}"])
        return m

    rows = []
    m = fresh_plan("one")
    t = time.perf_counter()
    run([BIN / "ghlog", "pseudolabel", "--manifest", m, "--models", models])
    base = time.perf_counter() - t
    rows.append(("one process", 1, base))
    for w in (1, 2, 4):
        m = fresh_plan(f"procs{w}")
        t = time.perf_counter()
        ps = [subprocess.Popen([str(BIN / "ghlog"), "pseudolabel", "--manifest", str(m),
                                "--models", str(models), "--shard-index", str(i),
                                "--shard-count", str(w)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL) for i in range(w)]
        assert all(p.wait() == 0 for p in ps)
        rows.append(("plain processes", w, time.perf_counter() - t))
    ray_init = []
    for w in (1, 2, 4):
        m = fresh_plan(f"ray{w}")
        r = run([PY, DRIVER, "--manifest", m, "--shards", a.logs, "--num-cpus", w,
                 "--ghlog", BIN / "ghlog", "--work", work / f"ray{w}", "--", "pseudolabel",
                 "--models", models])
        rep = json.loads(r.stdout)
        ray_init.append(rep["init_seconds"])
        rows.append((f"Ray, {a.logs} tasks", w, rep["run_seconds"]))
    print(f"{a.logs} logs x {a.frames} frames (640x480 JPEG), bench models, {os.cpu_count()} cores")
    print("| runner | workers | wall s | frames/s | vs one process |")
    print("|---|---|---|---|---|")
    for name, w, secs in rows:
        print(f"| {name} | {w} | {secs:.2f} | {frames / secs:.2f} | {base / secs:.2f}x |")
    print(f"Ray local cluster start: {', '.join(f'{s:.1f}' for s in ray_init)} s")
    # Per-task overhead: T tasks of `true` on one slot, against T runs of `true`.
    t = time.perf_counter()
    for _ in range(a.tasks):
        subprocess.run(["true"], check=True)
    direct = (time.perf_counter() - t) / a.tasks
    empty = work / "empty.jsonl"
    empty.write_text("")
    r = run([PY, DRIVER, "--manifest", empty, "--shards", a.tasks, "--num-cpus", 1,
             "--ghlog", "true", "--work", work / "rayover", "--", "noop"])
    rep = json.loads(r.stdout)
    per = rep["run_seconds"] / a.tasks
    print(f"per task: Ray {1e3 * per:.1f} ms, direct `true` {1e3 * direct:.1f} ms, "
          f"overhead {1e3 * (per - direct):.1f} ms ({a.tasks} tasks, 1 slot)")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
