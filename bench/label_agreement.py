#!/usr/bin/env python3
"""Pixel agreement of the fused labels of two pseudolabel outputs of the same log (e.g. the CPU
and the CUDA run of scripts/device-check.sh): every `TOPIC` message of A is paired with B's at
the same log time, and every pixel compared, unlabelled ones included. Read with the `mcap` and
`mcap-ros2-support` packages, not with ghlog. Prints one JSON line; exits 1 when the agreement
is below `--min` or a frame is missing or differs in size.

usage: python bench/label_agreement.py A.mcap B.mcap [--topic /camera/image_raw/pseudolabel] [--min 0.999]
"""
import argparse
import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def labels(path, topic):
    """Log time -> (width, height, class ids) of every label message on `topic`."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, message, ros in reader.iter_decoded_messages(topics=[topic]):
            ids = np.frombuffer(bytes(ros.data), dtype=np.uint8).reshape(ros.height, ros.step)
            out[message.log_time] = (ros.width, ros.height, ids[:, : ros.width])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--topic", default="/camera/image_raw/pseudolabel")
    ap.add_argument("--min", type=float, default=0.999, help="fail below this share of equal pixels")
    a = ap.parse_args()
    la, lb = labels(a.a, a.topic), labels(a.b, a.topic)
    missing = sorted(set(la) ^ set(lb))
    same = total = 0
    for t in sorted(set(la) & set(lb)):
        (wa, ha, x), (wb, hb, y) = la[t], lb[t]
        if (wa, ha) != (wb, hb):
            print(f"frame at log time {t}: {wa}x{ha} in {a.a}, {wb}x{hb} in {a.b}", file=sys.stderr)
            sys.exit(1)
        same += int(np.count_nonzero(x == y))
        total += x.size
    share = same / total if total else 0.0
    print(json.dumps({"topic": a.topic, "frames": len(set(la) & set(lb)), "missing_frames": len(missing),
                      "pixels": total, "equal": same, "agreement": share}))
    if missing or not total or share < a.min:
        print(f"agreement {share:.6f} (need {a.min}), {len(missing)} frames in only one file", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
