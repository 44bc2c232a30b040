#!/usr/bin/env python3
"""Interop check of ghlog against third-party MCAP writers and readers.

`interop.py write DIR` writes logs with mcap-ros2-support, rosbags (a rosbag2 bag and ROS 1
serialization), foxglove-sdk (protobuf) and the plain `mcap` writer (Foxglove JSON), and records
in DIR/expected.npz the pixels or bytes each message holds, as those tools put them there.

`interop.py check DIR OUT` reads what `ghlog extract --format png` (OUT/png) and `--format keep`
(OUT/keep) wrote for each log and compares it with the expectation: raw frames must decode to
exactly the written pixels (BGR read back as RGB), compressed payloads must be byte-identical.

`interop.py check-log LOG OUT` reads LOG with the Python `mcap` reader and `mcap-ros2-support`
decoder and checks ghlog's extraction of it the same way (used on the shared CamVid logs).
Exits non-zero with a message on the first mismatch.
"""
import io
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

START = 1_700_000_000_000_000_000
W, H = 48, 36


def frame(seed, i):
    rng = np.random.default_rng(seed * 1000 + i)
    return rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)


def jpeg(arr):
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=85)
    return buf.getvalue()


def png(arr):
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def pad_rows(raw, row_bytes, step):
    out = np.full((raw.shape[0], step), 0xEE, dtype=np.uint8)
    out[:, :row_bytes] = raw.reshape(raw.shape[0], row_bytes)
    return out.tobytes()


IMAGE_MSG = """std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
COMPRESSED_MSG = """std_msgs/Header header
string format
uint8[] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def header(t):
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "cam"}


def write_mcap_ros2(path, expected):
    """mcap-ros2-support: rgb8, bgr8 with row padding, mono16 big endian, JPEG."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        img = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSG)
        comp = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_MSG)
        for i in range(4):
            t = START + i * 100_000_000
            a = frame(1, i)
            w.write_message("/rgb", img, {"header": header(t), "height": H, "width": W, "encoding": "rgb8",
                                          "is_bigendian": 0, "step": W * 3, "data": a.tobytes()}, log_time=t, publish_time=t)
            expected[f"ros2|/rgb|{t}"] = a
            bgr = a[:, :, ::-1].copy()
            w.write_message("/bgr", img, {"header": header(t), "height": H, "width": W, "encoding": "bgr8",
                                          "is_bigendian": 0, "step": W * 3 + 4,
                                          "data": pad_rows(bgr, W * 3, W * 3 + 4)}, log_time=t, publish_time=t)
            expected[f"ros2|/bgr|{t}"] = a
            depth = (a[:, :, 0].astype(np.uint16) << 8) | a[:, :, 1]
            w.write_message("/depth", img, {"header": header(t), "height": H, "width": W, "encoding": "16UC1",
                                            "is_bigendian": 1, "step": W * 2,
                                            "data": depth.astype(">u2").tobytes()}, log_time=t, publish_time=t)
            expected[f"ros2|/depth|{t}"] = depth
            j = jpeg(a)
            w.write_message("/cam/compressed", comp, {"header": header(t), "format": "jpeg", "data": j},
                            log_time=t, publish_time=t)
            expected[f"ros2|/cam/compressed|{t}"] = np.frombuffer(j, dtype=np.uint8)
        w.finish()


def write_rosbags(bag_dir, expected):
    """rosbags: a rosbag2 bag with MCAP storage (a directory), rgba8 and PNG."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Img = ts.types["sensor_msgs/msg/Image"]
    Comp = ts.types["sensor_msgs/msg/CompressedImage"]
    Hdr = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ci = w.add_connection("/rgba", Img.__msgtype__, typestore=ts)
        cc = w.add_connection("/png/compressed", Comp.__msgtype__, typestore=ts)
        for i in range(4):
            t = START + i * 100_000_000
            a = frame(2, i)
            alpha = (np.arange(H * W, dtype=np.uint32).reshape(H, W) * 7 % 256).astype(np.uint8)
            rgba = np.dstack([a, alpha])
            hdr = Hdr(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
            m = Img(header=hdr, height=H, width=W, encoding="rgba8", is_bigendian=0, step=W * 4,
                    data=rgba.reshape(-1))
            w.write(ci, t, ts.serialize_cdr(m, Img.__msgtype__))
            expected[f"rosbags|/rgba|{t}"] = rgba
            p = png(a)
            m = Comp(header=hdr, format="png", data=np.frombuffer(p, dtype=np.uint8))
            w.write(cc, t, ts.serialize_cdr(m, Comp.__msgtype__))
            expected[f"rosbags|/png/compressed|{t}"] = np.frombuffer(p, dtype=np.uint8)


def write_ros1(path, expected):
    """ROS 1 serialization by rosbags, written with the plain mcap writer: bgra8 and mono8."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Img = ts.types["sensor_msgs/msg/Image"]
    Hdr = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    msgdef, _ = ts.generate_msgdef("sensor_msgs/msg/Image", ros_version=1)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/Image", "ros1msg", msgdef.encode())
        cb = w.register_channel("/bgra", "ros1", sid)
        cm = w.register_channel("/mono", "ros1", sid)
        for i in range(3):
            t = START + i * 100_000_000
            a = frame(3, i)
            alpha = np.full((H, W), 200 - i, dtype=np.uint8)
            bgra = np.dstack([a[:, :, ::-1], alpha])
            hdr = Hdr(seq=i, stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
            m = Img(header=hdr, height=H, width=W, encoding="bgra8", is_bigendian=0, step=W * 4,
                    data=bgra.reshape(-1))
            w.add_message(cb, t, ts.serialize_ros1(m, "sensor_msgs/msg/Image"), t, sequence=i)
            expected[f"ros1|/bgra|{t}"] = np.dstack([a, alpha])
            mono = a[:, :, 1].copy()
            m = Img(header=hdr, height=H, width=W, encoding="mono8", is_bigendian=0, step=W, data=mono.reshape(-1))
            w.add_message(cm, t, ts.serialize_ros1(m, "sensor_msgs/msg/Image"), t, sequence=i)
            expected[f"ros1|/mono|{t}"] = mono
        w.finish()


def write_foxglove(path, expected):
    """foxglove-sdk: foxglove.RawImage (rgb8) and CompressedImage (JPEG), protobuf."""
    import foxglove
    from foxglove.channels import CompressedImageChannel, RawImageChannel
    from foxglove.messages import CompressedImage, RawImage, Timestamp

    writer = foxglove.open_mcap(str(path), allow_overwrite=True)
    raw = RawImageChannel("/fox/raw")
    comp = CompressedImageChannel("/fox/compressed")
    for i in range(4):
        t = START + i * 100_000_000
        a = frame(4, i)
        ts = Timestamp(sec=t // 10**9, nsec=t % 10**9)
        raw.log(RawImage(timestamp=ts, frame_id="cam", width=W, height=H, encoding="rgb8", step=W * 3,
                         data=a.tobytes()), log_time=t)
        expected[f"foxglove|/fox/raw|{t}"] = a
        j = jpeg(a)
        comp.log(CompressedImage(timestamp=ts, frame_id="cam", data=j, format="jpeg"), log_time=t)
        expected[f"foxglove|/fox/compressed|{t}"] = np.frombuffer(j, dtype=np.uint8)
    writer.close()


def write_json(path, expected):
    """plain mcap: foxglove.RawImage in JSON (bgr8, base64 data)."""
    import base64

    from mcap.writer import Writer

    schema = {"type": "object", "properties": {"data": {"type": "string", "contentEncoding": "base64"}}}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("foxglove.RawImage", "jsonschema", json.dumps(schema).encode())
        ch = w.register_channel("/json/raw", "json", sid)
        for i in range(3):
            t = START + i * 100_000_000
            a = frame(5, i)
            msg = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "cam", "width": W,
                   "height": H, "encoding": "bgr8", "step": W * 3,
                   "data": base64.b64encode(a[:, :, ::-1].tobytes()).decode()}
            w.add_message(ch, t, json.dumps(msg).encode(), t)
            expected[f"json|/json/raw|{t}"] = a
        w.finish()


LOGS = {
    "ros2": ("mcap_ros2.mcap", write_mcap_ros2),
    "rosbags": ("rosbags_bag", write_rosbags),
    "ros1": ("ros1.mcap", write_ros1),
    "foxglove": ("foxglove.mcap", write_foxglove),
    "json": ("json.mcap", write_json),
}


def cmd_write(out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    expected = {}
    for name, (file, fn) in LOGS.items():
        fn(out / file, expected)
    np.savez(out / "expected.npz", **expected)
    (out / "logs.json").write_text(json.dumps({k: v[0] for k, v in LOGS.items()}))


def slug(topic):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in topic.strip("/"))


def compare(label, kind_png, kind_keep, want, png_path, keep_path):
    if want.dtype == np.uint8 and want.ndim == 1:
        got = keep_path.read_bytes()
        if got != want.tobytes():
            raise SystemExit(f"{label}: kept payload differs ({len(got)} vs {want.size} bytes)")
        return
    got = np.array(Image.open(png_path))
    if got.shape != want.shape or got.dtype != want.dtype or not np.array_equal(got, want):
        raise SystemExit(f"{label}: pixels differ (got {got.shape} {got.dtype}, want {want.shape} {want.dtype})")


def cmd_check(d, out):
    d, out = Path(d), Path(out)
    expected = np.load(d / "expected.npz")
    checked = 0
    for key in expected.files:
        name, topic, t = key.split("|")
        base_png = out / name / "png"
        base_keep = out / name / "keep"
        want = expected[key]
        ext = {b"\xff\xd8": ".jpg", b"\x89P": ".png"}.get(want[:2].tobytes(), ".png") if want.ndim == 1 else ".png"
        compare(key, None, None, want, base_png / slug(topic) / f"{t}.png", base_keep / slug(topic) / f"{t}{ext}")
        # The manifest line of the frame must carry the header and size.
        lines = [json.loads(l) for l in (base_png / "manifest.jsonl").read_text().splitlines()]
        line = next((l for l in lines if l["topic"] == topic and l["log_time_ns"] == int(t)), None)
        if line is None:
            raise SystemExit(f"{key}: no manifest line")
        if line["header_stamp_ns"] != int(t) or line["frame_id"] != "cam" or (line["width"], line["height"]) != (W, H):
            raise SystemExit(f"{key}: manifest line wrong: {line}")
        checked += 1
    print(f"interop: {checked} frames from {len(LOGS)} third-party writers match")


def cmd_check_log(log, out):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = Path(out)
    n = 0
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if schema.name == "sensor_msgs/msg/CompressedImage":
                got = (out / "keep" / slug(channel.topic) / f"{message.log_time}.jpg").read_bytes()
                if got != bytes(msg.data):
                    raise SystemExit(f"{log} {channel.topic} {message.log_time}: payload differs")
                n += 1
            elif schema.name == "sensor_msgs/msg/Image":
                a = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
                a = a.reshape(msg.height, msg.width, 3)
                if msg.encoding == "bgr8":
                    a = a[:, :, ::-1]
                got = np.array(Image.open(out / "png" / slug(channel.topic) / f"{message.log_time}.png"))
                if not np.array_equal(got, a):
                    raise SystemExit(f"{log} {channel.topic} {message.log_time}: pixels differ")
                n += 1
    if n == 0:
        raise SystemExit(f"{log}: no image message read")
    print(f"interop: {n} frames of {log} match the Python mcap reader")


def cmd_check_pseudo(log, family):
    """Reads a `ghlog pseudolabel` output with third-party decoders: mcap-ros2-support for ROS 2,
    protobuf classes built from the log's own FileDescriptorSet for Foxglove."""
    from mcap.reader import make_reader

    factories = []
    if family == "ros2":
        from mcap_ros2.decoder import DecoderFactory
        factories = [DecoderFactory()]
    else:
        from mcap_protobuf.decoder import DecoderFactory
        factories = [DecoderFactory()]
    camera, labels, colors = {}, {}, {}
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=factories)
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if "Image" not in schema.name:
                continue
            stamp = msg.header.stamp if family == "ros2" else msg.timestamp
            frame_id = msg.header.frame_id if family == "ros2" else msg.frame_id
            if channel.topic.endswith("/pseudolabel"):
                # Class ids as a greyscale PNG (the default) or raw mono8.
                if hasattr(msg, "format"):
                    img = Image.open(io.BytesIO(bytes(msg.data)))
                    a, encoding = np.array(img), f"{msg.format} {img.mode}"
                    ok = msg.format == "png" and img.mode == "L"
                else:
                    a = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width]
                    encoding, ok = msg.encoding, msg.encoding == "mono8"
                if not ok or not set(np.unique(a)) <= {0, 1, 2, 255}:
                    raise SystemExit(f"{channel.topic}: bad label image {encoding} {np.unique(a)}")
                labels[message.log_time] = (stamp, frame_id)
            elif channel.topic.endswith("/pseudolabel/color"):
                if hasattr(msg, "format"):
                    ok = msg.format == "jpeg" and Image.open(io.BytesIO(bytes(msg.data))).mode == "RGB"
                else:
                    ok = msg.encoding == "rgb8" and msg.step == msg.width * 3
                if not ok:
                    raise SystemExit(f"{channel.topic}: bad colour image")
                colors[message.log_time] = True
            elif channel.topic.endswith("/compressed"):
                camera[message.log_time] = (stamp, frame_id)
    if not labels or set(labels) != set(camera) or set(colors) != set(camera):
        raise SystemExit(f"labels at {sorted(labels)} but camera at {sorted(camera)}")
    for t, (stamp, frame_id) in labels.items():
        cs, cf = camera[t]
        def sec(s):
            whole = getattr(s, "sec", None) if hasattr(s, "sec") else s.seconds
            frac = next(getattr(s, a) for a in ("nanosec", "nsec", "nanos") if hasattr(s, a))
            return whole, frac

        if sec(stamp) != sec(cs) or frame_id != cf:
            raise SystemExit(f"label at {t}: stamp/frame_id {sec(stamp)} {frame_id} differ from the camera's {sec(cs)} {cf}")
    print(f"interop: {len(labels)} label frames of {log} read by the Python decoders, synced to the camera")


def cmd_write_rosbag2(bag_dir):
    """A rosbag2 bag with MCAP storage, written by rosbags (profile `ros2`, a `rosbag2` metadata
    record): two image topics (rgba8, PNG)."""
    expected = {}
    write_rosbags(Path(bag_dir), expected)
    print(next(Path(bag_dir).glob("*.mcap")))


def cmd_check_ros2_tools(log, labels, encoding):
    """A ghlog output of a ROS 2 log as ROS 2 tools see it: with ROS 2 labels, rosbags'
    AnyReader opens it (it needs the `ros2` profile) and reads every message the Python mcap
    reader reads, the label messages deserialize with rosbags' own typestore; with labels of
    another encoding the file claims no profile (a `ros2` profile would promise ROS 2 channels).
    `labels` label frames per label topic; no `rosbag2` metadata record describes another
    file's messages."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    with open(log, "rb") as f:
        r = make_reader(f)
        profile = r.get_header().profile
        counts = {}
        for _, channel, _ in r.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        stale = [m.name for m in r.iter_metadata() if m.name == "rosbag2"]
    if stale:
        raise SystemExit(f"{log}: a copied rosbag2 metadata record describes the input")
    label_topics = [t for t in counts if t.endswith("/pseudolabel")]
    if not label_topics or any(counts[t] != int(labels) for t in label_topics):
        raise SystemExit(f"label topics {label_topics}: {counts}")
    if encoding != "ros2":
        if profile != "":
            raise SystemExit(f"{log}: {encoding} labels under profile {profile!r}")
        print(f"ros2 tools: {encoding} labels, no profile claimed; the mcap reader reads "
              f"{sum(counts.values())} messages")
        return
    if profile != "ros2":
        raise SystemExit(f"{log}: profile {profile!r}, not ros2")
    got = {}
    decoded = 0
    with AnyReader([Path(log)]) as ar:
        for conn, t, raw in ar.messages():
            got[conn.topic] = got.get(conn.topic, 0) + 1
            if conn.topic.endswith("/pseudolabel") and conn.msgtype == "sensor_msgs/msg/Image":
                m = ar.deserialize(raw, conn.msgtype)
                if m.encoding != "mono8" or m.height * m.step != len(m.data):
                    raise SystemExit(f"{conn.topic} at {t}: bad label image")
                decoded += 1
            elif conn.topic.endswith("/pseudolabel") and conn.msgtype == "sensor_msgs/msg/CompressedImage":
                m = ar.deserialize(raw, conn.msgtype)
                ids = np.array(Image.open(io.BytesIO(bytes(m.data))))
                if m.format != "png" or ids.ndim != 2 or not set(np.unique(ids)) <= {0, 1, 2, 255}:
                    raise SystemExit(f"{conn.topic} at {t}: bad label image")
                decoded += 1
    if got != counts:
        raise SystemExit(f"rosbags read {got}, the mcap reader {counts}")
    print(f"ros2 tools: rosbags reads {sum(got.values())} messages on {len(got)} topics of {log}, "
          f"{decoded} label images decoded")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        cmd_write(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "check":
        cmd_check(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 4 and sys.argv[1] == "check-log":
        cmd_check_log(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 4 and sys.argv[1] == "check-pseudo":
        cmd_check_pseudo(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 3 and sys.argv[1] == "write-rosbag2":
        cmd_write_rosbag2(sys.argv[2])
    elif len(sys.argv) == 5 and sys.argv[1] == "check-ros2-tools":
        cmd_check_ros2_tools(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        raise SystemExit(__doc__)
