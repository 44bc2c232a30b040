#!/usr/bin/env python3
"""Independent check of `ghlog score`: writes random ground-truth and prediction label PNGs
(with ignore pixels, ids outside the target classes, unlabelled predictions and one class absent
from a frame) and the figures a numpy `bincount` scorer computes from them.

usage: score_numpy.py write DIR [FRAMES] [WIDTH] [HEIGHT]
       score_numpy.py score GT_DIR PRED_DIR        (the numpy scorer alone, for the benchmark)
"""
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

N = 3          # plant, artificial_object, ground
IGNORE = 255


def confusion(gt, pred):
    """Rows: true class 0..N-1; columns: predicted 0..N-1 and N = unlabelled."""
    scored = gt < N  # ignore (255) and other ids are not scored
    t = gt[scored].astype(np.int64)
    p = pred[scored].astype(np.int64)
    p = np.where(p < N, p, N)
    return np.bincount(t * (N + 1) + p, minlength=N * (N + 1)).reshape(N, N + 1)


def metrics(cm):
    tp = np.diag(cm[:, :N]).astype(np.float64)
    fp = cm[:, :N].sum(axis=0) - tp
    fn = cm.sum(axis=1) - tp
    den = tp + fp + fn
    iou = [float(tp[c] / den[c]) if den[c] > 0 else None for c in range(N)]
    defined = [x for x in iou if x is not None]
    scored = int(cm.sum())
    labelled = scored - int(cm[:, N].sum())
    fn_l = cm[:, :N].sum(axis=1) - tp
    den_l = tp + fp + fn_l
    liou = [float(tp[c] / den_l[c]) if den_l[c] > 0 else None for c in range(N)]
    ld = [x for x in liou if x is not None]
    return {
        "iou": iou,
        "miou": sum(defined) / len(defined) if defined else None,
        "pixel_accuracy": float(tp.sum() / scored) if scored else None,
        "coverage": labelled / scored if scored else None,
        "labelled_iou": liou,
        "labelled_miou": sum(ld) / len(ld) if ld else None,
        "matrix": cm.tolist(),
    }


def write(d, frames=12, w=64, h=48):
    d = Path(d)
    (d / "gt").mkdir(parents=True, exist_ok=True)
    (d / "pred").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20261214)
    total = np.zeros((N, N + 1), dtype=np.int64)
    for i in range(frames):
        t = 1_700_000_000_000_000_000 + i * 100_000_000
        gt = rng.choice(np.array([0, 1, 2, IGNORE, 7], dtype=np.uint8), size=(h, w), p=[0.4, 0.2, 0.25, 0.1, 0.05])
        if i == 3:
            gt[gt == 1] = 0  # class 1 absent from this frame's truth
        pred = gt.copy()
        noise = rng.random((h, w))
        pred[noise < 0.2] = rng.integers(0, N, size=int((noise < 0.2).sum()), dtype=np.uint8)
        pred[(noise >= 0.2) & (noise < 0.3)] = IGNORE
        pred[(noise >= 0.3) & (noise < 0.32)] = 9
        Image.fromarray(gt).save(d / "gt" / f"{t}.png")
        Image.fromarray(pred).save(d / "pred" / f"{t}.png")
        total += confusion(gt, pred)
    (d / "expected.json").write_text(json.dumps(metrics(total)))


def score(gt_dir, pred_dir):
    total = np.zeros((N, N + 1), dtype=np.int64)
    for p in sorted(Path(pred_dir).glob("*.png")):
        g = Path(gt_dir) / p.name
        if g.exists():
            total += confusion(np.array(Image.open(g)), np.array(Image.open(p)))
    print(json.dumps(metrics(total)))


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "write":
        write(sys.argv[2], *map(int, sys.argv[3:6]))
    elif len(sys.argv) == 4 and sys.argv[1] == "score":
        score(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)
