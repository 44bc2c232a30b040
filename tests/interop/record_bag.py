"""A bag as `ros2 bag record -a` leaves it on a robot with an RGB-D camera, written by rosbags.

Usage: record_bag.py OUT_DIR [--frames N]

Writes OUT_DIR/robot_bag/: a rosbag2 bag directory (MCAP storage) split into two files
(`robot_bag_0.mcap`, `robot_bag_1.mcap`, as `--max-bag-duration` splits), its
`metadata.yaml` listing both, with:

- /camera/color/image_raw             sensor_msgs/Image rgb8 (the colour camera)
- /camera/color/image_raw/compressed  the same frames as JPEG (image_transport), 1 ms later
- /camera/depth/image_rect_raw        Image 16UC1 (millimetres)
- /camera/aligned_depth/image_raw     Image 32FC1 (metres)
- /camera/infra1/image_rect_raw       Image mono16 (infrared)
- /camera/depth/image_rect_raw/compressedDepth  CompressedImage "16UC1; compressedDepth png"
- /rosout                             rcl_interfaces/Log, one line

With `--clash`, also `/camera2` and `/camera2/compressed`, two JPEG topics whose labels would
share one label topic.

Frames at 10 Hz, 96x72. Prints one JSON line: the bag directory and its per-topic counts.
"""

import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import yaml
from PIL import Image as PilImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

W, H = 96, 72
T0 = 1_700_000_000_000_000_000


def colour_frame(i):
    """A scene the test models label: green plants over brown ground, a grey post."""
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :] = (120, 90, 60)
    img[: H // 2, :] = (40, 160 + (i % 5) * 10, 40)
    img[:, W // 3 : W // 3 + 8] = (150, 150, 150)
    return img


def main():
    out = Path(sys.argv[1])
    frames = int(sys.argv[sys.argv.index("--frames") + 1]) if "--frames" in sys.argv else 10
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    Compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Log = ts.types["rcl_interfaces/msg/Log"]

    def header(t, frame_id):
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame_id)

    def raw(t, frame_id, encoding, arr, step):
        return Image(
            header=header(t, frame_id),
            height=H,
            width=W,
            encoding=encoding,
            is_bigendian=0,
            step=step,
            data=np.frombuffer(arr.tobytes(), np.uint8),
        )

    def compressed(t, frame_id, fmt, data):
        return Compressed(header=header(t, frame_id), format=fmt, data=np.frombuffer(data, np.uint8))

    bag = out / "robot_bag"
    if bag.exists():
        shutil.rmtree(bag)
    bag.mkdir(parents=True)
    halves = [range(0, frames // 2), range(frames // 2, frames)]
    metas = []
    counts = {}
    for part, rng in enumerate(halves):
        tmp = out / f"robot_bag_part{part}"
        if tmp.exists():
            shutil.rmtree(tmp)
        with Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {}

            def put(topic, msg, t):
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
                w.write(conns[topic], t, ts.serialize_cdr(msg, msg.__msgtype__))
                counts[topic] = counts.get(topic, 0) + 1

            if part == 0:
                put("/rosout", Log(stamp=Time(sec=T0 // 10**9, nanosec=0), level=20, name="camera",
                                   msg="camera started", file="", function="", line=0), T0)
            for i in rng:
                t = T0 + i * 100_000_000
                rgb = colour_frame(i)
                put("/camera/color/image_raw", raw(t, "color", "rgb8", rgb, W * 3), t + 1000)
                jpeg = io.BytesIO()
                PilImage.fromarray(rgb).save(jpeg, format="JPEG", quality=90)
                put("/camera/color/image_raw/compressed",
                    compressed(t, "color", "rgb8; jpeg compressed bgr8", jpeg.getvalue()), t + 1_000_000)
                depth = (np.arange(W * H, dtype=np.uint16).reshape(H, W) % 4000 + 500)
                put("/camera/depth/image_rect_raw", raw(t, "depth", "16UC1", depth, W * 2), t + 2000)
                metres = depth.astype(np.float32) / 1000.0
                put("/camera/aligned_depth/image_raw", raw(t, "color", "32FC1", metres, W * 4), t + 3000)
                ir = (np.arange(W * H, dtype=np.uint16).reshape(H, W) * 7 % 65535).astype(np.uint16)
                put("/camera/infra1/image_rect_raw", raw(t, "infra1", "mono16", ir, W * 2), t + 4000)
                png = io.BytesIO()
                PilImage.fromarray(depth.astype(np.uint16)).save(png, format="PNG")
                # compressedDepth: a 12-byte config header (format, depth quantisation) + PNG.
                payload = np.zeros(3, np.float32).tobytes() + png.getvalue()
                put("/camera/depth/image_rect_raw/compressedDepth",
                    compressed(t, "depth", "16UC1; compressedDepth png", payload), t + 5000)
                if "--clash" in sys.argv:
                    for k, topic in enumerate(["/camera2", "/camera2/compressed"]):
                        put(topic, compressed(t, "camera2", "jpeg", jpeg.getvalue()), t + 6000 + k)
        name = f"robot_bag_{part}.mcap"
        shutil.move(str(tmp / f"robot_bag_part{part}.mcap"), str(bag / name))
        metas.append(yaml.safe_load((tmp / "metadata.yaml").read_text()))
        shutil.rmtree(tmp)

    # One bag of two files, as a split recording's metadata.yaml describes it.
    info = metas[0]["rosbag2_bagfile_information"]
    files = []
    for part, m in enumerate(metas):
        f = m["rosbag2_bagfile_information"]["files"][0]
        f["path"] = f"robot_bag_{part}.mcap"
        files.append(f)
    info["files"] = files
    info["relative_file_paths"] = [f["path"] for f in files]
    info["message_count"] = sum(f["message_count"] for f in files)
    start = files[0]["starting_time"]["nanoseconds_since_epoch"]
    last = files[-1]
    end = last["starting_time"]["nanoseconds_since_epoch"] + last["duration"]["nanoseconds"]
    info["starting_time"]["nanoseconds_since_epoch"] = start
    info["duration"]["nanoseconds"] = end - start
    topics = {}
    for m in metas:
        for t in m["rosbag2_bagfile_information"]["topics_with_message_count"]:
            name = t["topic_metadata"]["name"]
            if name in topics:
                topics[name]["message_count"] += t["message_count"]
            else:
                topics[name] = t
    info["topics_with_message_count"] = list(topics.values())
    (bag / "metadata.yaml").write_text(yaml.safe_dump(metas[0], sort_keys=False))
    print(json.dumps({"bag": str(bag), "counts": counts}))


if __name__ == "__main__":
    main()
