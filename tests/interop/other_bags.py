"""Bags in the storages that are not MCAP, written by rosbags, and their outputs read back.

Usage:
  other_bags.py write OUT_DIR [FRAMES]
                                writes the bags below (10 frames unless given), prints one
                                JSON line of their paths
  other_bags.py labels LOG      prints one JSON line: for each label message of
                                /camera/color/image_raw/pseudolabel read by rosbags, its
                                header stamp (ns) and the SHA-256 of its class ids

Written in OUT_DIR, each with the same 10 frames (record_bag.py's scene, 96x72 at 10 Hz) on
/camera/color/image_raw (sensor_msgs/Image rgb8), the JPEG of each on
/camera/color/image_raw/compressed and one /rosout line:

- db3_bag/         a rosbag2 bag in sqlite3 storage (`db3_bag.db3`, `metadata.yaml`), as
                   ROS 2 Iron and later write it (a `message_definitions` table)
- humble_db3_bag/  the same without message definitions, as Humble writes it
- zstd_db3_bag/, zstd_mcap_bag/   rosbag2 bags in sqlite3 and MCAP storage whose messages are
                   each compressed with zstd (`ros2 bag record --compression-mode message
                   --compression-format zstd`)
- camera_none.bag, camera_bz2.bag, camera_lz4.bag   ROS 1 bags, chunks plain, bz2, lz4
- camera_cut.bag   camera_none.bag cut short (its recorder killed: no index)
"""

import hashlib
import io
import json
import shutil
import sqlite3
import sys
from pathlib import Path

import numpy as np
import yaml
from PIL import Image as PilImage

sys.path.insert(0, str(Path(__file__).parent))
from record_bag import H, T0, W, colour_frame  # noqa: E402

FRAMES = 10
COLOUR = "/camera/color/image_raw"


def messages(ts):
    """(topic, type, message, log time) of the recording, in log-time order."""
    Image = ts.types["sensor_msgs/msg/Image"]
    Compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    ros1 = "seq" in Header.__dataclass_fields__
    Log = ts.types["rosgraph_msgs/msg/Log" if ros1 else "rcl_interfaces/msg/Log"]

    def header(t):
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        if ros1:
            return Header(seq=0, stamp=stamp, frame_id="color")
        return Header(stamp=stamp, frame_id="color")

    log = dict(stamp=Time(sec=T0 // 10**9, nanosec=0), level=20, name="camera",
               msg="camera started", file="", function="", line=0)
    if ros1:
        log = dict(header=header(T0), level=2, name="camera", msg="camera started", file="",
                   function="", line=0, topics=[])
    out = [("/rosout", Log.__msgtype__, Log(**log), T0)]
    for i in range(FRAMES):
        t = T0 + i * 100_000_000
        rgb = colour_frame(i)
        out.append((COLOUR, Image.__msgtype__, Image(
            header=header(t), height=H, width=W, encoding="rgb8", is_bigendian=0, step=W * 3,
            data=np.frombuffer(rgb.tobytes(), np.uint8)), t + 1000))
        jpeg = io.BytesIO()
        PilImage.fromarray(rgb).save(jpeg, format="JPEG", quality=90)
        out.append((COLOUR + "/compressed", Compressed.__msgtype__, Compressed(
            header=header(t), format="rgb8; jpeg compressed bgr8",
            data=np.frombuffer(jpeg.getvalue(), np.uint8)), t + 1_000_000))
    return out


def write_db3(bag, definitions=True, storage="sqlite3", per_message_zstd=False):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.writer import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    if bag.exists():
        shutil.rmtree(bag)
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    w = Writer(bag, version=8, storage_plugin=plugin)
    if per_message_zstd:
        w.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with w:
        conns = {}
        for topic, ty, msg, t in messages(ts):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(msg, ty))
    if not definitions:
        # Humble's storage: no definitions, no type hashes (bag version 5).
        db = sqlite3.connect(next(bag.glob("*.db3")))
        db.execute("DROP TABLE message_definitions")
        db.execute("ALTER TABLE topics DROP COLUMN type_description_hash")
        db.execute("UPDATE schema SET schema_version = 3")
        db.commit()
        db.close()
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        info = meta["rosbag2_bagfile_information"]
        info["version"] = 5
        for t in info["topics_with_message_count"]:
            t["topic_metadata"].pop("type_description_hash", None)
        (bag / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))


def write_ros1(path, compression):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    path.unlink(missing_ok=True)
    w = Writer(path)
    if compression != "none":
        w.set_compression({"bz2": Writer.CompressionFormat.BZ2,
                           "lz4": Writer.CompressionFormat.LZ4}[compression])
    # Small chunks: the 10 frames span several, as a long recording's do.
    w.chunk_threshold = 64 * 1024
    with w:
        conns = {}
        for topic, ty, msg, t in messages(ts):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, ty, typestore=ts)
            w.write(conns[topic], t, ts.serialize_ros1(msg, ty))


def cmd_write(out):
    out.mkdir(parents=True, exist_ok=True)
    write_db3(out / "db3_bag")
    write_db3(out / "humble_db3_bag", definitions=False)
    write_db3(out / "zstd_db3_bag", per_message_zstd=True)
    write_db3(out / "zstd_mcap_bag", storage="mcap", per_message_zstd=True)
    paths = {"db3": str(out / "db3_bag"), "humble_db3": str(out / "humble_db3_bag"),
             "zstd_db3": str(out / "zstd_db3_bag"), "zstd_mcap": str(out / "zstd_mcap_bag")}
    for c in ["none", "bz2", "lz4"]:
        write_ros1(out / f"camera_{c}.bag", c)
        paths[c] = str(out / f"camera_{c}.bag")
    whole = (out / "camera_none.bag").read_bytes()
    (out / "camera_cut.bag").write_bytes(whole[: len(whole) * 2 // 3])
    paths["cut"] = str(out / "camera_cut.bag")
    print(json.dumps(paths))


def cmd_labels(log):
    """A ROS 2 output through rosbags' AnyReader (as a Humble user reads it: its type store for
    the types a Humble bag has no definitions of); a ROS 1 output (an MCAP file of profile
    `ros1`, which AnyReader does not open) through the mcap reader and rosbags' ROS 1
    deserializer."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    log = Path(log)
    label = COLOUR + "/pseudolabel"
    got = {}

    def put(msg):
        stamp = msg.header.stamp
        got[str(stamp.sec * 10**9 + stamp.nanosec)] = hashlib.sha256(bytes(msg.data)).hexdigest()

    profile = "ros2"
    if log.is_file():
        with open(log, "rb") as f:
            profile = make_reader(f).get_header().profile
    if profile == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        with open(log, "rb") as f:
            for schema, _, message in make_reader(f).iter_messages(topics=[label]):
                put(ts.deserialize_ros1(message.data, schema.name.replace("/", "/msg/", 1)))
    else:
        with AnyReader([log], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as ar:
            conns = [c for c in ar.connections if c.topic == label]
            for conn, _, raw in ar.messages(connections=conns):
                put(ar.deserialize(raw, conn.msgtype))
    print(json.dumps(got))


if __name__ == "__main__":
    if len(sys.argv) > 3:
        FRAMES = int(sys.argv[3])
    {"write": cmd_write, "labels": cmd_labels}[sys.argv[1]](Path(sys.argv[2]))
