#!/usr/bin/env python3
"""Raw camera encodings to RGB: ghlog's frame layer against OpenCV's cvtColor (as cv_bridge
converts them), side by side in one run, milliseconds a frame (median of REPEAT).

  .venv/bin/python bench/raw_bench.py [--width 1920] [--height 1080] [--repeat 30]

ghlog: `target/release/examples/convert_raw` (`cargo build --release -p ghlog-frames --examples`),
one thread. OpenCV: `cv2.cvtColor` on the same bytes, at one thread (`cv2.setNumThreads(1)`)
and at its default. docs/benchmarks.md has the figures.
"""
import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

# encoding: (bytes a pixel as stored, numpy dtype, channels of the stored array, cvtColor code)
CASES = {
    "bayer_rggb8": (1, np.uint8, 1, cv2.COLOR_BayerBG2RGB),
    "bayer_rggb16": (2, np.uint16, 1, cv2.COLOR_BayerBG2RGB),
    "yuv422": (2, np.uint8, 2, cv2.COLOR_YUV2RGB_UYVY),
    "yuv422_yuy2": (2, np.uint8, 2, cv2.COLOR_YUV2RGB_YUYV),
    "nv12": (None, np.uint8, 1, cv2.COLOR_YUV2RGB_NV12),
    "nv21": (None, np.uint8, 1, cv2.COLOR_YUV2RGB_NV21),
    "bgr8": (3, np.uint8, 3, cv2.COLOR_BGR2RGB),
}


_BYTES = np.empty(0, np.uint8)


def frame_bytes(n):
    """The pseudo-random bytes convert_raw makes (an LCG), so both convert the same frame: one
    sequence, made once for the largest frame, its first `n` bytes."""
    global _BYTES
    if len(_BYTES) < n:
        out = np.empty(n, np.uint8)
        state = 1
        for i in range(n):
            state = (state * 1103515245 + 12345) & 0xFFFFFFFF
            out[i] = (state >> 16) & 0xFF
        _BYTES = out
    return _BYTES[:n].copy()


def opencv_ms(enc, w, h, repeat):
    bpp, dtype, ch, code = CASES[enc]
    if bpp is None:  # NV12 / NV21: a luma plane and a half-height chroma plane
        raw = frame_bytes(w * h * 3 // 2).reshape(h * 3 // 2, w)
    else:
        raw = frame_bytes(w * h * bpp).view(dtype).reshape((h, w) if ch == 1 else (h, w, ch))
    ms = []
    for _ in range(repeat):
        t = time.perf_counter()
        cv2.cvtColor(raw, code)
        ms.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ms)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--bin", type=Path, default=Path("target/release/examples/convert_raw"))
    a = ap.parse_args()
    encs = list(CASES)
    frame_bytes(a.width * a.height * 3)
    out = subprocess.run([str(a.bin), str(a.width), str(a.height), str(a.repeat), *encs],
                         check=True, capture_output=True, text=True).stdout
    ghlog = {r["encoding"]: r["ms"] for r in map(json.loads, out.splitlines())}
    default_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    one = {e: opencv_ms(e, a.width, a.height, a.repeat) for e in encs}
    cv2.setNumThreads(default_threads)
    many = {e: opencv_ms(e, a.width, a.height, a.repeat) for e in encs}
    print(f"{a.width}x{a.height}, median of {a.repeat}; OpenCV {cv2.__version__} "
          f"(default {default_threads} threads)")
    print(f"{'encoding':14} {'ghlog ms':>9} {'OpenCV 1 thr':>13} {'OpenCV default':>15} {'OpenCV-1/ghlog':>15}")
    for e in encs:
        print(f"{e:14} {ghlog[e]:9.2f} {one[e]:13.2f} {many[e]:15.2f} {one[e] / ghlog[e]:15.2f}")


if __name__ == "__main__":
    main()
