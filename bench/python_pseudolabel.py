#!/usr/bin/env python3
"""The reference Python pipeline for ghlog's pseudolabel benchmark: the same job as
`ghlog pseudolabel LOG --models MODELS.json -o OUT` (unanimity fusion) written the way a user
would with `mcap` + `mcap-ros2-support` + Pillow + numpy + `onnxruntime`: read the ROS 2 log,
decode each JPEG frame, resize and normalise it for every source, run the sessions, argmax,
resize back (nearest), convert to the target classes with the preset tables, fuse where every
source agrees, write every original message plus `T/pseudolabel` (mono8) and
`T/pseudolabel/color` (overlay, rgb8) into a new zstd-chunked MCAP.

Sessions: intra-op threads = cores, spinning off (idle threads that spin steal the cores from
the other sessions), graph optimisation level all, the same as ghlog.

usage: python_pseudolabel.py LOG MODELS.json OUT [--threads N]
"""
import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

SEP = "=" * 80 + "\n"
IMAGE_MSGDEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n" + SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n"
    "string frame_id\n" + SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
# The paper's Table 1: target of each source class, in output order (written out again here,
# independently of ghlog's presets).
P, A, G, O = "plant", "artificial_object", "ground", "other"
PRESETS = {
    "camvid": [O, A, A, G, G, P, A, A, A, O, O, O],
    "cityscapes": [G, G, A, A, A, A, A, A, P, G, O, O, O, A, A, A, A, A, A, O],
    "forest": [G, P, P, O, A],
    "greenhouse": [P, A, G],
}
PALETTE = np.array([[0, 158, 115], [230, 159, 0], [0, 114, 178]], dtype=np.uint16)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("models")
    ap.add_argument("out")
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    cfg_path = Path(a.models)
    cfg = json.loads(cfg_path.read_text())
    targets = cfg["target_classes"]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sources = []
    for s in cfg["sources"]:
        sess = ort.InferenceSession(str(cfg_path.parent / s["model"]), opts, providers=["CPUExecutionProvider"])
        inp = s["input"]
        lut = np.full(256, 255, dtype=np.uint8)
        for i, t in enumerate(PRESETS[s["preset"]]):
            if t in targets:
                lut[i] = targets.index(t)
        sources.append({
            "sess": sess, "input": sess.get_inputs()[0].name, "output": s.get("output"),
            "size": (inp["width"], inp["height"]), "bgr": inp.get("color", "rgb") == "bgr",
            "scale": np.float32(inp.get("scale", 255.0)),
            "mean": np.array(inp.get("mean", [0, 0, 0]), dtype=np.float32).reshape(3, 1, 1),
            "std": np.array(inp.get("std", [1, 1, 1]), dtype=np.float32).reshape(3, 1, 1),
            "lut": lut,
        })
    encode = serialize_dynamic("sensor_msgs/msg/Image", IMAGE_MSGDEF)["sensor_msgs/msg/Image"]
    started = time.perf_counter()
    frames = 0
    with open(a.log, "rb") as f, open(a.out, "wb") as o:
        w = Writer(o, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="python-reference")
        image_schema = w.register_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_MSGDEF.encode())
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        channels, label_channels = {}, {}
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if channel.id not in channels:
                sid = w.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid, channel.metadata)
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
            if schema is None or schema.name != "sensor_msgs/msg/CompressedImage":
                continue
            rgb = Image.open(io.BytesIO(bytes(msg.data))).convert("RGB")
            fw, fh = rgb.size
            frame = np.asarray(rgb)
            preds = []
            for s in sources:
                x = np.asarray(rgb.resize(s["size"], Image.BILINEAR), dtype=np.float32)
                if s["bgr"]:
                    x = x[:, :, ::-1]
                x = ((x.transpose(2, 0, 1) / s["scale"] - s["mean"]) / s["std"])[None].astype(np.float32)
                logits = s["sess"].run([s["output"]] if s["output"] else None, {s["input"]: x})[0][0]
                lab = logits.argmax(axis=0).astype(np.uint8)
                h, wd = lab.shape
                yi = ((np.arange(fh) + 0.5) * h / fh).astype(np.int64).clip(0, h - 1)
                xi = ((np.arange(fw) + 0.5) * wd / fw).astype(np.int64).clip(0, wd - 1)
                preds.append(s["lut"][lab[yi[:, None], xi[None, :]]])
            fused = preds[0].copy()
            for p in preds[1:]:
                fused[p != fused] = 255
            overlay = frame.copy()
            m = fused != 255
            overlay[m] = ((frame[m].astype(np.uint16) + PALETTE[fused[m]]) // 2).astype(np.uint8)
            base = channel.topic[: -len("/compressed")] if channel.topic.endswith("/compressed") else channel.topic
            for topic, enc, data, step in ((base + "/pseudolabel", "mono8", fused, fw),
                                           (base + "/pseudolabel/color", "rgb8", overlay, fw * 3)):
                if topic not in label_channels:
                    label_channels[topic] = w.register_channel(topic, "cdr", image_schema)
                payload = encode({"header": msg.header, "height": fh, "width": fw, "encoding": enc,
                                  "is_bigendian": 0, "step": step, "data": data.tobytes()})
                w.add_message(label_channels[topic], message.log_time, payload, message.publish_time)
            frames += 1
        w.finish()
    secs = time.perf_counter() - started
    print(json.dumps({"frames": frames, "seconds": secs, "fps": frames / secs}))


if __name__ == "__main__":
    sys.exit(main())
