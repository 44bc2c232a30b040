#!/usr/bin/env python3
"""The pure inference throughput of a models config from Python's onnxruntime, in one of the
runtime set-ups a user could pick: every source's session run back to back on tensors prepared
once (no decoding, no post-processing, no I/O), one warm-up run not timed. One set-up per
process (the global thread pool is set once). Prints one JSON line.

usage: PYTHONPATH=.ort python bench/pure_ort_loop.py MODELS.json --setup global-spin [--frames 60]
set-ups: global-spin   one global intra-op pool (`set_global_thread_pool_sizes(T, 1)`,
                       `use_per_session_threads = False`), spinning as onnxruntime's default (on)
         session-spin  a pool per session (`intra_op_num_threads = T`), spinning on
         session-nospin  a pool per session, `session.intra_op.allow_spinning = 0`
"""
import argparse
import json
import os
import time

import numpy as np
import onnxruntime as ort


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("models", help="a ghlog models config")
    ap.add_argument("--setup", required=True, choices=["global-spin", "session-spin", "session-nospin"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--threads", type=int, default=0, help="intra-op threads (0: one per core)")
    a = ap.parse_args()
    threads = a.threads or os.cpu_count()
    config = json.load(open(a.models))
    base = os.path.dirname(os.path.abspath(a.models))
    if a.setup == "global-spin":
        ort.set_global_thread_pool_sizes(threads, 1)
    sessions, feeds = [], []
    rng = np.random.default_rng(12345)
    for s in config["sources"]:
        so = ort.SessionOptions()
        if a.setup == "global-spin":
            so.use_per_session_threads = False
        else:
            so.intra_op_num_threads = threads
            so.inter_op_num_threads = 1
            if a.setup == "session-nospin":
                so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sess = ort.InferenceSession(os.path.join(base, s["model"]), so, providers=["CPUExecutionProvider"])
        shape = (1, 3, s["input"]["height"], s["input"]["width"])
        x = rng.standard_normal(shape, dtype=np.float32)
        sessions.append(sess)
        feeds.append({sess.get_inputs()[0].name: x})
    out_names = [[sess.get_outputs()[0].name] for sess in sessions]
    for sess, feed, names in zip(sessions, feeds, out_names):
        sess.run(names, feed)
    t = time.perf_counter()
    for _ in range(a.frames):
        for sess, feed, names in zip(sessions, feeds, out_names):
            sess.run(names, feed)
    secs = time.perf_counter() - t
    print(json.dumps({"setup": a.setup, "frames": a.frames, "seconds": secs, "fps": a.frames / secs}))


if __name__ == "__main__":
    main()
