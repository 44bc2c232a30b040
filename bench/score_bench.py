#!/usr/bin/env python3
"""ghlog score benchmark: `ghlog score` against a numpy `bincount` scorer (tests/interop/
score_numpy.py) reading the same label PNGs, side by side in one run. Labels: 1000 generated
640x480 greenhouse hand labels as ground truth, and the labels of a different seed as the
"prediction". Checks that both give the same mIoU, reports wall time, CPU time, peak RSS, ratio.

usage: python bench/score_bench.py [--frames 1000] [--repeat 3] [--work DIR]
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from extract_bench import BIN, ROOT, measured  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--work", type=Path, default=ROOT / "target" / "bench-score")
    args = ap.parse_args()
    dirs = {}
    for name, seed in (("gt", 7), ("pred", 8)):
        d = args.work / f"{name}-{args.frames}"
        if not (d / "labels").exists():
            subprocess.run([BIN / "ghlog-fixtures", "--out", d, "--frames", str(args.frames), "--width", "640",
                            "--height", "480", "--seed", str(seed), "--encoding", "jpeg"], check=True,
                           stdout=subprocess.DEVNULL)
        dirs[name] = d / "labels"
    ghlog = [BIN / "ghlog", "score", "--gt", dirs["gt"], "--pred", f"p={dirs['pred']}", "--json"]
    numpy = [sys.executable, ROOT / "tests" / "interop" / "score_numpy.py", "score", dirs["gt"], dirs["pred"]]
    g = json.loads(subprocess.run(ghlog, capture_output=True, check=True).stdout)["predictions"][0]
    n = json.loads(subprocess.run(numpy, capture_output=True, check=True).stdout)
    if abs(g["miou"] - n["miou"]) > 1e-9 or g["confusion"]["matrix"] != n["matrix"]:
        raise SystemExit(f"results differ: ghlog {g['miou']} numpy {n['miou']}")
    rows = {}
    for tool, cmd in (("ghlog", ghlog), ("numpy", numpy)):
        runs = sorted((measured(cmd) for _ in range(args.repeat)), key=lambda r: r["wall"])
        rows[tool] = runs[len(runs) // 2]
        print(json.dumps({tool: rows[tool]}), flush=True)
    g, p = rows["ghlog"], rows["numpy"]
    print()
    print("| scorer | frames | wall s | CPU s | frames/s | peak RSS MB |")
    print("|---|---|---|---|---|---|")
    for tool, r in rows.items():
        print(f"| {tool} | {args.frames} | {r['wall']:.2f} | {r['cpu']:.2f} | {args.frames / r['wall']:.0f} | {r['rss_kb'] / 1024:.1f} |")
    print(f"\nspeedup ghlog vs numpy: {p['wall'] / g['wall']:.2f}x (same mIoU {n['miou']:.6f})")


if __name__ == "__main__":
    main()
