#!/usr/bin/env python3
"""The reference Python extractor for ghlog's extract benchmark: what a user would write with
`mcap` + `mcap-ros2-support` + Pillow. Writes DIR/<topic-slug>/<log_time>.<ext> like
`ghlog extract`, `keep` (compressed payload bytes as they are), `png` (Pillow's default zlib
level 6) or `png-fast` (zlib level 1, the closest to ghlog's fast deflate).

usage: python_extract.py LOG OUT {keep,png,png-fast}
"""
import io
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image


def slug(topic):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in topic.strip("/"))


def main(log, out, fmt):
    out = Path(out)
    level = 1 if fmt == "png-fast" else 6
    n = 0
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            d = out / slug(channel.topic)
            if schema.name == "sensor_msgs/msg/CompressedImage":
                d.mkdir(parents=True, exist_ok=True)
                data = bytes(msg.data)
                if fmt == "keep":
                    (d / f"{message.log_time}.jpg").write_bytes(data)
                else:
                    Image.open(io.BytesIO(data)).save(d / f"{message.log_time}.png", compress_level=level)
            elif schema.name == "sensor_msgs/msg/Image":
                d.mkdir(parents=True, exist_ok=True)
                a = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)
                a = a[:, : msg.width * 3].reshape(msg.height, msg.width, 3)
                if msg.encoding == "bgr8":
                    a = a[:, :, ::-1]
                Image.fromarray(a).save(d / f"{message.log_time}.png", compress_level=level)
            else:
                continue
            n += 1
    print(n)


if __name__ == "__main__":
    main(*sys.argv[1:4])
