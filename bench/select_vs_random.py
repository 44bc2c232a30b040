"""Does `ghlog select` point a person at the real mistakes? Chooses N frames of a pseudo-label
MCAP with the criteria and with `--random SEED` for several seeds (same gap and spread rules),
and with each criterion alone,
scores each choice's pseudo-labels against hand labels with `ghlog score`, and prints the mIoU
(unlabelled pixels count as misses), the labelled mIoU (labelled pixels alone) and the coverage
of each: a lower figure for the criteria's choice means it found worse labels than chance.

    python3 bench/select_vs_random.py PSEUDO.mcap LABELS_DIR [--count 10] [--min-gap 0.5]
        [--seeds 20] [--ghlog target/release/ghlog]
"""

import argparse
import json
import statistics
import subprocess
import tempfile
from pathlib import Path


def choose_and_score(ghlog, log, gt, out, count, gap, extra):
    subprocess.run(
        [ghlog, "-q", "select", log, "-n", str(count), "--min-gap", str(gap), "-o", out] + extra,
        check=True,
        stderr=subprocess.DEVNULL,
    )
    r = subprocess.run(
        [ghlog, "-q", "score", "--gt", gt, "--pred", f"chosen={out}/manifest.jsonl", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    # Exit 3: hand labels of frames not chosen (expected).
    if r.returncode not in (0, 3):
        raise SystemExit(f"ghlog score failed ({r.returncode})")
    p = json.loads(r.stdout)["predictions"][0]
    return p["miou"], p["labelled"]["miou"], p["coverage"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("gt")
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--min-gap", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--ghlog", default="target/release/ghlog")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = {}
        rows["select (criteria)"] = [
            choose_and_score(a.ghlog, a.log, a.gt, f"{tmp}/sel", a.count, a.min_gap, [])
        ]
        for c in ["disagreement", "confidence", "flicker", "rarity"]:
            w = ",".join(f"{o}={int(o == c)}" for o in ["disagreement", "confidence", "flicker", "rarity"])
            rows[f"select, {c} alone"] = [
                choose_and_score(
                    a.ghlog, a.log, a.gt, f"{tmp}/{c}", a.count, a.min_gap, ["--weights", w]
                )
            ]
        rows[f"random ({a.seeds} seeds)"] = [
            choose_and_score(
                a.ghlog, a.log, a.gt, f"{tmp}/r{s}", a.count, a.min_gap, ["--random", str(s)]
            )
            for s in range(a.seeds)
        ]
        all_frames = subprocess.run(
            [a.ghlog, "-q", "score", "--gt", a.gt, "--pred",
             f"all={a.log}:/camera/image_raw/pseudolabel", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        )
        p = json.loads(all_frames.stdout)["predictions"][0]
        rows["every frame"] = [(p["miou"], p["labelled"]["miou"], p["coverage"])]
    print(f"{a.count} frames, min gap {a.min_gap} s")
    print("| choice | mIoU | labelled mIoU | coverage |")
    print("|---|---|---|---|")
    for name, vals in rows.items():
        cells = []
        for k in range(3):
            xs = [v[k] * 100 for v in vals]
            if len(xs) == 1:
                cells.append(f"{xs[0]:.1f}")
            else:
                cells.append(
                    f"{statistics.mean(xs):.1f} (min {min(xs):.1f}, max {max(xs):.1f})"
                )
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
