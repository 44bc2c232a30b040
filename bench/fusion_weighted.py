"""Reliability-weighted fusion against unanimity, majority and soft on a labelled log: the hand
labels of half the frames (every other one, by log time) fit the sources' per-class weights
(`ghlog score --reliability-out`), the other half scores every fusion's pseudo-labels (mIoU with
unlabelled pixels as misses, labelled mIoU, coverage), so the weights are never scored on the
frames they were fitted on.

    python3 bench/fusion_weighted.py LOG.mcap MODELS.json LABELS_DIR
        [--supports 0.5,0.64,0.66,0.68,0.7] [--soft-thresholds 0.6,0.7,0.8]
        [--ghlog target/release/ghlog]
"""

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path


def run(cmd, ok=(0,)):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if r.returncode not in ok:
        raise SystemExit(f"{' '.join(map(str, cmd))}: exit {r.returncode}\n{r.stderr.decode()}")
    return r.stdout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("models")
    ap.add_argument("labels")
    ap.add_argument("--supports", default="0.5,0.64,0.66,0.68,0.7")
    ap.add_argument("--soft-thresholds", default="0.6,0.7,0.8",
                    help="soft fusion with these --min-confidence values, for coverage matches")
    ap.add_argument("--ghlog", default="target/release/ghlog")
    a = ap.parse_args()
    g = a.ghlog
    sources = [s["name"] for s in json.load(open(a.models))["sources"]]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        files = sorted(Path(a.labels).glob("*.png"), key=lambda p: int(p.stem))
        fit, test = tmp / "fit", tmp / "test"
        fit.mkdir()
        test.mkdir()
        for k, f in enumerate(files):
            os.symlink(f.resolve(), (fit if k % 2 == 0 else test) / f.name)
        # The sources' own predictions, once, and their reliability on the fitting half.
        base = tmp / "sources.mcap"
        run([g, "-q", "pseudolabel", a.log, "--models", a.models, "--keep-sources", "-o", base])
        cam = "/camera/image_raw"
        rel = tmp / "reliability.json"
        preds = [x for s in sources for x in ("--pred", f"{s}={base}:{cam}/source/{s}")]
        run([g, "-q", "score", "--gt", fit, *preds, "--reliability-out", rel], ok=(0, 3))
        weights = json.loads(rel.read_text())
        runs = [("unanimity", []), ("majority", ["--fusion", "majority"]),
                ("soft", ["--fusion", "soft"])]
        for t in filter(None, a.soft_thresholds.split(",")):
            runs.append((f"soft, min confidence {t}", ["--fusion", "soft", "--min-confidence", t]))
        for metric in ["precision", "iou"]:
            for sup in filter(None, a.supports.split(",")):
                runs.append((f"weighted ({metric}, min support {sup})",
                             ["--fusion", "weighted", "--reliability", rel,
                              "--reliability-metric", metric, "--min-support", sup]))
        rows = []
        for name, extra in runs:
            out = tmp / "f.mcap"
            started = time.time()
            run([g, "-q", "pseudolabel", a.log, "--models", a.models, "-o", out, "--overwrite", *extra])
            took = time.time() - started
            r = json.loads(run([g, "-q", "score", "--gt", test, "--pred",
                                f"f={out}:{cam}/pseudolabel", "--json"], ok=(0, 3)))
            p = r["predictions"][0]
            rows.append((name, p, took))
        classes = r["classes"]
    print(f"fitting frames: {len(list(files[0::2]))}, scored frames: {len(list(files[1::2]))}")
    print("weights (precision per class, fitted):")
    for s in sources:
        print(f"  {s}: " + ", ".join(
            "-" if v is None else f"{v:.3f}" for v in weights["sources"][s]["precision"]))
    print("weights (IoU per class, fitted):")
    for s in sources:
        print(f"  {s}: " + ", ".join(
            "-" if v is None else f"{v:.3f}" for v in weights["sources"][s]["iou"]))
    head = " | ".join(classes)
    print(f"| fusion | {head} | mIoU | labelled mIoU | coverage |")
    print("|---|" + "---|" * (len(classes) + 3))
    for name, p, _ in rows:
        ious = " | ".join(
            "-" if p["iou"][c] is None else f"{p['iou'][c] * 100:.1f}" for c in classes)
        print(f"| {name} | {ious} | {p['miou'] * 100:.1f} | {p['labelled']['miou'] * 100:.1f} | {p['coverage'] * 100:.1f} |")


if __name__ == "__main__":
    main()
