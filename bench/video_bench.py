#!/usr/bin/env python3
"""Video benchmarks, side by side in one run (docs/benchmarks.md, "Video"):

1. `extract`: a 1920x1080 H.264 log (x264 High through PyAV, keyframe every 30 frames, no
   B-frames, `foxglove.CompressedVideo` written by foxglove-sdk) through `ghlog extract` against
   PyAV's own decode-and-convert of the same messages (the Python `mcap` reader, FFmpeg's H.264
   decoder with its default threads, `to_ndarray("rgb24")`: the fastest pure loop at hand, and
   it writes no files), and against the same jobs in Python (that loop writing each frame as PNG
   with OpenCV, or as binary PPM as `--format pnm` does, the writes on two threads). Runs
   alternate; the ratios of frames/s are given per run and as medians.
   The frame layer alone (`ghlog-frames`'s `decode_video` example: the same decode and
   conversion, no files written) is measured beside them, so the cost of writing the frames
   (PNG or JPEG encoding) is seen apart from the decoder's.
2. `pseudolabel`: the same frames as JPEG (`foxglove.CompressedImage`) and as H.264, labelled
   with the same models (`--models`), alternating; the ratio of frames/s once running.

usage: python bench/video_bench.py [--frames 150] [--repeat 3] [--models models/real/models.json]
       [--pl-frames 60] [--work DIR]
Run it through scripts/bench.sh video, which builds the release binaries first.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release"
sys.path.insert(0, str(ROOT / "tests" / "interop"))
import cameras  # noqa: E402  (the test's scene and encoder, so the bench and the test agree)


def write_h264(path, frames, size, keyint):
    w, h = size
    packets = cameras.encode("libx264", [cameras.scene(i, w, h) for i in range(frames)],
                             {"x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0:bframes=0",
                              "preset": "veryfast", "profile": "high"})
    cameras.write_video_log(path, "foxglove", "h264", packets)


def write_jpeg(path, frames, size):
    import io

    import foxglove
    from foxglove.channels import CompressedImageChannel
    from foxglove.messages import CompressedImage, Timestamp
    from PIL import Image

    w, h = size
    mcap = foxglove.open_mcap(str(path), allow_overwrite=True)
    ch = CompressedImageChannel("/camera/image")
    for k in range(frames):
        t = cameras.START + k * cameras.STEP
        buf = io.BytesIO()
        Image.fromarray(cameras.scene(k, w, h)).save(buf, format="JPEG", quality=90)
        ch.log(CompressedImage(timestamp=Timestamp(sec=t // 10**9, nsec=t % 10**9), frame_id="cam",
                               data=buf.getvalue(), format="jpeg"), log_time=t)
    mcap.close()


def pyav_decode(path):
    """Frames/s of PyAV's decode-and-convert of every message of the log."""
    import av
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    start = time.perf_counter()
    dec = av.CodecContext.create("h264", "r")
    n = 0
    with open(path, "rb") as f:
        for _, _, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            for fr in dec.decode(av.Packet(msg.data)):
                fr.to_ndarray(format="rgb24")
                n += 1
    for fr in dec.decode(None):
        fr.to_ndarray(format="rgb24")
        n += 1
    return n / (time.perf_counter() - start), n


def pyav_extract(path, out, fmt):
    """Frames/s of the same job in Python: PyAV's decode-and-convert, each frame written by a
    pool of two threads (file writes and OpenCV release the GIL), as fast a pure loop as this
    machine allows: `png` by OpenCV (libpng at zlib level 1), `ppm` as `extract --format pnm`
    writes it (the Netpbm header, then the array's own bytes, to a temporary name renamed into
    place)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    import av
    import cv2
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    def write_ppm(name, img):
        tmp = out / f".{name}.tmp"
        with open(tmp, "wb") as f:
            f.write(b"P6\n%d %d\n255\n" % (img.shape[1], img.shape[0]))
            f.write(img.data)
        os.replace(tmp, out / name)

    def write_png(name, img):
        cv2.imwrite(str(out / name), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])

    write, pixels = {"png": (write_png, "bgr24"), "ppm": (write_ppm, "rgb24")}[fmt]
    start = time.perf_counter()
    dec = av.CodecContext.create("h264", "r")
    n = 0
    with ThreadPoolExecutor(2) as pool, open(path, "rb") as f:
        jobs = []
        messages = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        for packet in [av.Packet(m.data) for _, _, _, m in messages] + [None]:
            for fr in dec.decode(packet):
                jobs.append(pool.submit(write, f"{n}.{fmt}", fr.to_ndarray(format=pixels)))
                n += 1
                if len(jobs) > 8:
                    jobs.pop(0).result()
        for j in jobs:
            j.result()
    return n / (time.perf_counter() - start), n


def ghlog_extract(path, out, fmt):
    start = time.perf_counter()
    subprocess.run([BIN / "ghlog", "extract", path, "-o", out, "--format", fmt, "--overwrite", "-q"], check=True,
                   stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    n = sum(1 for line in (Path(out) / "manifest.jsonl").read_text().splitlines() if line)
    return n / wall, n


def ghlog_decode_only(path):
    r = subprocess.run([BIN / "examples" / "decode_video", path], check=True, capture_output=True, text=True)
    v = json.loads(r.stdout)
    return v["frames_per_s"], v["frames"]


def ghlog_pseudolabel(path, models, out):
    r = subprocess.run([BIN / "ghlog", "pseudolabel", path, "--models", models, "-o", out, "--overwrite", "--json",
                        "-q"], check=True, capture_output=True, text=True)
    report = json.loads(r.stdout)
    return report["steady_frames_per_s"], sum(report["frames"].values())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--models", default=str(ROOT / "models" / "real" / "models.json"))
    ap.add_argument("--pl-frames", type=int, default=60)
    ap.add_argument("--work")
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="ghlog-video-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "h264_1080p.mcap"
    if not log.exists():
        write_h264(log, a.frames, (1920, 1080), 30)
    results = {"extract": [], "pseudolabel": []}
    for r in range(a.repeat):
        ref, n_ref = pyav_decode(log)
        ref_png, _ = pyav_extract(log, work / "pyav-png", "png")
        ref_pnm, n_ref_pnm = pyav_extract(log, work / "pyav-pnm", "ppm")
        layer, n_layer = ghlog_decode_only(log)
        ours, n = ghlog_extract(log, work / "out", "png")
        ours_jpeg, _ = ghlog_extract(log, work / "out-jpeg", "jpeg")
        ours_pnm, n_pnm = ghlog_extract(log, work / "out-pnm", "pnm")
        assert n == n_ref == n_layer == n_pnm == n_ref_pnm == a.frames, (n, n_ref, n_layer, n_pnm, n_ref_pnm)
        row = {"pyav_fps": round(ref, 1), "pyav_png_fps": round(ref_png, 1),
               "pyav_pnm_fps": round(ref_pnm, 1), "ghlog_decode_fps": round(layer, 1),
               "ghlog_png_fps": round(ours, 1), "ghlog_jpeg_fps": round(ours_jpeg, 1),
               "ghlog_pnm_fps": round(ours_pnm, 1),
               "ratio_decode": round(layer / ref, 3), "ratio_png": round(ours / ref, 3),
               "ratio_png_same_job": round(ours / ref_png, 3), "ratio_jpeg": round(ours_jpeg / ref, 3),
               "ratio_pnm": round(ours_pnm / ref, 3), "ratio_pnm_same_job": round(ours_pnm / ref_pnm, 3)}
        results["extract"].append(row)
        print("extract", json.dumps(row), flush=True)
    if Path(a.models).exists():
        size = (480, 360)
        video, jpeg = work / "pl_h264.mcap", work / "pl_jpeg.mcap"
        if not video.exists():
            write_h264(video, a.pl_frames, size, 10)
            write_jpeg(jpeg, a.pl_frames, size)
        for r in range(a.repeat):
            fj, nj = ghlog_pseudolabel(jpeg, a.models, work / "pl_jpeg.pseudo.mcap")
            fv, nv = ghlog_pseudolabel(video, a.models, work / "pl_h264.pseudo.mcap")
            assert nj == nv == a.pl_frames, (nj, nv)
            row = {"jpeg_fps": round(fj, 2), "h264_fps": round(fv, 2), "ratio": round(fv / fj, 3)}
            results["pseudolabel"].append(row)
            print("pseudolabel", json.dumps(row), flush=True)
    else:
        print(f"pseudolabel: skipped, no models config at {a.models} (scripts/import-real-models.sh)")
    summary = {k: statistics.median(r[k] for r in results["extract"])
               for k in ("ratio_decode", "ratio_png", "ratio_png_same_job", "ratio_jpeg", "ratio_pnm",
                         "ratio_pnm_same_job")}
    if results["pseudolabel"]:
        summary["pseudolabel_ratio"] = statistics.median(r["ratio"] for r in results["pseudolabel"])
    print("median", json.dumps(summary))


if __name__ == "__main__":
    main()
