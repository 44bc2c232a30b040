#!/usr/bin/env python3
"""Cameras as robots record them, made by third-party tools, and what ghlog must get from them.

`cameras.py write DIR` writes one log per case into DIR and, in DIR/expected.npz, the pixels a
third-party decoder gives for each message (keyed `<log>|<log_time_ns>`):

- raw driver encodings (ROS 2 `sensor_msgs/msg/Image`, written by rosbags): Bayer (8 and 16 bit),
  `yuv422` (UYVY), `yuv422_yuy2` (YUYV), NV12, NV21, 16-bit colour (with alpha too); expected: OpenCV's `cvtColor`
  with the codes `cv_bridge` uses;
- video (`foxglove.CompressedVideo` by foxglove-sdk, protobuf; ROS 2
  `foxglove_msgs/msg/CompressedVideo` by rosbags): streams made by FFmpeg's encoders through
  PyAV (x264 High and Constrained Baseline, x265 Main, SVT-AV1, libvpx VP9, a 1080p stream, a
  stream with B-frames, a recording that starts mid-GOP, a damaged packet, a lost H.264 and a
  lost H.265 P-frame, x265's open groups of pictures and a recording that starts at one of their
  CRA keyframes); expected: FFmpeg's
  own decode of the same packets (PyAV, `to_ndarray("rgb24")`), each frame at the log time of
  the message its picture came in.

DIR/cases.json lists each log with what ghlog must report (frames, skipped, notes).

`cameras.py check DIR OUT` compares what `ghlog extract --format png` wrote in OUT/<log>/ with
the expectation: raw frames within 1 of OpenCV on every channel (and on average within 0.05),
video frames at 40 dB PSNR or better, every expected frame present and no other. Prints one line
a log and exits non-zero at the first mismatch.
"""
import json
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

START = 1_700_000_000_000_000_000
STEP = 100_000_000  # 10 Hz


def scene(i, w, h):
    """A picture with edges, gradients, texture and motion, of the kind a camera sees."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    r = 128 + 100 * np.sin((x + 4 * i) / (w / 9.0))
    g = 128 + 100 * np.cos((y - 3 * i) / (h / 7.0))
    b = (x * 255.0 / max(w - 1, 1) + y * 80.0 / max(h - 1, 1) + 6 * i) % 256
    img = np.stack([r, g, b], axis=-1)
    # A moving block and a disc: sharp edges.
    bx, by = (20 + 5 * i) % max(w - w // 4, 1), h // 5
    img[by:by + h // 3, bx:bx + w // 4] = [230, 40, 30]
    cy, cx = h * 0.65, w * 0.5 + 3 * i
    img[(x - cx) ** 2 + (y - cy) ** 2 < (h / 7.0) ** 2] = [20, 200, 60]
    rng = np.random.default_rng(1000 + i)
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


# --- raw encodings ---------------------------------------------------------------------------

def bayer(rgb, pattern):
    """The mosaic a sensor with this colour filter array records."""
    h, w, _ = rgb.shape
    ch = {"r": 0, "g": 1, "b": 2}
    out = np.empty((h, w), dtype=rgb.dtype)
    for dy in range(2):
        for dx in range(2):
            c = ch[pattern[dy * 2 + dx]]
            out[dy::2, dx::2] = rgb[dy::2, dx::2, c]
    return out


def rgb_to_yuv(rgb):
    """BT.601 limited range, as a camera's ISP writes it."""
    f = rgb.astype(np.float32)
    yy = 16 + 0.257 * f[..., 0] + 0.504 * f[..., 1] + 0.098 * f[..., 2]
    u = 128 - 0.148 * f[..., 0] - 0.291 * f[..., 1] + 0.439 * f[..., 2]
    v = 128 + 0.439 * f[..., 0] - 0.368 * f[..., 1] - 0.071 * f[..., 2]
    return [np.clip(np.rint(c), 0, 255).astype(np.uint8) for c in (yy, u, v)]


def raw_case(encoding, rgb):
    """(data bytes, step, big endian, expected RGB) of one frame in `encoding`."""
    import cv2

    h, w, _ = rgb.shape
    # cv_bridge's codes: bayer_rggb8 is OpenCV's BayerBG, and so on.
    bayer_codes = {"rggb": cv2.COLOR_BayerBG2RGB, "bggr": cv2.COLOR_BayerRG2RGB,
                   "gbrg": cv2.COLOR_BayerGR2RGB, "grbg": cv2.COLOR_BayerGB2RGB}
    if encoding.startswith("bayer_"):
        pattern, bits = encoding[6:10], encoding[10:]
        src = rgb if bits == "8" else rgb.astype(np.uint16) * 257 + np.uint16(3)
        mosaic = bayer(src, pattern)
        want = cv2.cvtColor(mosaic, bayer_codes[pattern])
        dtype = "<u2" if bits == "16" else np.uint8
        return mosaic.astype(dtype).tobytes(), w * mosaic.itemsize, False, want
    yy, u, v = rgb_to_yuv(rgb)
    if encoding in ("yuv422", "yuv422_yuy2"):
        u2 = ((u[:, 0::2].astype(np.uint16) + u[:, 1::2]) // 2).astype(np.uint8)
        v2 = ((v[:, 0::2].astype(np.uint16) + v[:, 1::2]) // 2).astype(np.uint8)
        packed = np.empty((h, w * 2), dtype=np.uint8)
        if encoding == "yuv422":  # UYVY
            packed[:, 0::4], packed[:, 1::4], packed[:, 2::4], packed[:, 3::4] = u2, yy[:, 0::2], v2, yy[:, 1::2]
            code = cv2.COLOR_YUV2RGB_UYVY
        else:  # YUYV
            packed[:, 0::4], packed[:, 1::4], packed[:, 2::4], packed[:, 3::4] = yy[:, 0::2], u2, yy[:, 1::2], v2
            code = cv2.COLOR_YUV2RGB_YUY2
        want = cv2.cvtColor(packed.reshape(h, w, 2), code)
        return packed.tobytes(), w * 2, False, want
    if encoding in ("nv12", "nv21"):
        u4 = u.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)).round().astype(np.uint8)
        v4 = v.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)).round().astype(np.uint8)
        chroma = np.empty((h // 2, w), dtype=np.uint8)
        first, second = (u4, v4) if encoding == "nv12" else (v4, u4)
        chroma[:, 0::2], chroma[:, 1::2] = first, second
        planes = np.vstack([yy, chroma])
        code = cv2.COLOR_YUV2RGB_NV12 if encoding == "nv12" else cv2.COLOR_YUV2RGB_NV21
        return planes.tobytes(), w, False, cv2.cvtColor(planes, code)
    if encoding in ("rgb16", "bgr16"):
        wide = rgb.astype(np.uint16) * 257
        stored = wide if encoding == "rgb16" else wide[:, :, ::-1]
        # Big endian, as a driver on a big-endian host writes it (`is_bigendian` 1).
        return stored.astype(">u2").tobytes(), w * 6, True, wide
    if encoding in ("rgba16", "bgra16"):
        # Alpha kept (a 16-bit RGBA PNG), here not constant, so it is seen to be.
        wide = rgb.astype(np.uint16) * 257
        rgba = np.dstack([wide, 65535 - wide[:, :, 1]])
        stored = rgba if encoding == "rgba16" else cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA)
        want = stored if encoding == "rgba16" else cv2.cvtColor(stored, cv2.COLOR_BGRA2RGBA)
        # Little endian this time (`is_bigendian` 0).
        return stored.astype("<u2").tobytes(), w * 8, False, want
    raise SystemExit(f"unknown encoding {encoding}")


RAW = ["bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8", "bayer_rggb16", "bayer_gbrg16",
       "yuv422", "yuv422_yuy2", "nv12", "nv21", "rgb16", "bgr16", "rgba16", "bgra16"]


def write_raw(out, expected, cases):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Img = ts.types["sensor_msgs/msg/Image"]
    Hdr = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    w, h = 64, 48
    for enc in RAW:
        name = f"raw_{enc}"
        bag = out / name
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
            conn = wr.add_connection("/camera/image_raw", Img.__msgtype__, typestore=ts)
            for i in range(3):
                t = START + i * STEP
                data, step, big, want = raw_case(enc, scene(i, w, h))
                hdr = Hdr(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
                msg = Img(header=hdr, height=h, width=w, encoding=enc, is_bigendian=int(big), step=step,
                          data=np.frombuffer(data, dtype=np.uint8))
                wr.write(conn, t, ts.serialize_cdr(msg, Img.__msgtype__))
                expected[f"{name}|{t}"] = want
        cases[name] = {"kind": "raw", "path": name, "frames": 3, "skipped": 0, "notes": 0}


# --- video ------------------------------------------------------------------------------------

def encode(codec, frames, options, pix_fmt="yuv420p"):
    """The packets (bytes) FFmpeg's encoder makes of the frames, in decode order."""
    import av

    h, w, _ = frames[0].shape
    ctx = av.CodecContext.create(codec, "w")
    ctx.width, ctx.height, ctx.pix_fmt = w, h, pix_fmt
    ctx.time_base, ctx.framerate = Fraction(1, 10), 10
    ctx.options = options
    packets = []
    for i, a in enumerate(frames):
        f = av.VideoFrame.from_ndarray(a, format="rgb24")
        f.pts = i
        packets += [bytes(p) for p in ctx.encode(f)]
    packets += [bytes(p) for p in ctx.encode(None)]
    return packets


def reference_decode(codec, packets):
    """FFmpeg's decode of the packets: {packet index: RGB frame}, each picture under the index
    of the packet it came in (its pts)."""
    import av

    dec = av.CodecContext.create(codec, "r")
    out = {}

    def take(frames):
        for fr in frames:
            out[fr.pts] = fr.to_ndarray(format="rgb24")

    for k, data in enumerate(packets):
        if data is None:
            continue
        p = av.Packet(data)
        p.pts = k
        p.dts = k
        try:
            take(dec.decode(p))
        except av.error.InvalidDataError:
            pass
    take(dec.decode(None))
    return out


X264 = "keyint=10:min-keyint=10:scenecut=0:bframes=0"
VIDEO = {
    # name: (encoder, decoder, options, size, frames, writer)
    "h264_high": ("libx264", "h264", {"x264-params": X264, "profile": "high"}, (320, 240), 25, "foxglove"),
    "h264_baseline": ("libx264", "h264", {"x264-params": X264, "profile": "baseline"}, (318, 238), 25, "ros2"),
    "h265_main": ("libx265", "hevc", {"x265-params": "keyint=10:min-keyint=10:scenecut=0:bframes=0:repeat-headers=1:log-level=error"},
                  (320, 240), 25, "ros2"),
    "h264_main": ("libx264", "h264", {"x264-params": X264, "profile": "main"}, (320, 240), 12, "foxglove"),
    "h264_1080p": ("libx264", "h264", {"x264-params": "keyint=5:min-keyint=5:scenecut=0:bframes=0", "preset": "veryfast",
                                       "profile": "high"}, (1920, 1080), 6, "foxglove"),
    "h264_bframes": ("libx264", "h264", {"x264-params": "keyint=10:min-keyint=10:scenecut=0:bframes=2"}, (320, 240), 20,
                     "foxglove"),
    "av1": ("libsvtav1", "libdav1d", {"svtav1-params": "keyint=10:scd=0", "preset": "12"}, (320, 240), 12, "foxglove"),
    "vp9": ("libvpx-vp9", "vp9", {"g": "10", "deadline": "realtime", "cpu-used": "8"}, (320, 240), 12, "foxglove"),
    # x265 with B-frames and open groups of pictures (its default): each keyframe after the
    # first is a CRA whose leading pictures (RASL) refer to the pictures before it.
    "h265_open_gop": ("libx265", "hevc", {"x265-params": "keyint=10:min-keyint=10:scenecut=0:bframes=3:open-gop=1:"
                                                         "repeat-headers=1:log-level=error"}, (320, 240), 60, "foxglove"),
}

FOXGLOVE_VIDEO_MSG = "builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format\n"


def write_video_log(path, writer, fmt, packets):
    """The packets as one message each at 10 Hz, on /camera/video."""
    if writer == "foxglove":
        import foxglove
        from foxglove.channels import CompressedVideoChannel
        from foxglove.messages import CompressedVideo, Timestamp

        mcap = foxglove.open_mcap(str(path), allow_overwrite=True)
        ch = CompressedVideoChannel("/camera/video")
        for k, data in enumerate(packets):
            if data is None:
                continue
            t = START + k * STEP
            ch.log(CompressedVideo(timestamp=Timestamp(sec=t // 10**9, nsec=t % 10**9), frame_id="cam",
                                   data=data, format=fmt), log_time=t)
        mcap.close()
    elif writer == "json":
        # foxglove.CompressedVideo in JSON (base64 data), with the plain mcap writer.
        import base64

        from mcap.writer import Writer

        schema = {"title": "foxglove.CompressedVideo", "type": "object"}
        with open(path, "wb") as f:
            w = Writer(f)
            w.start()
            sid = w.register_schema("foxglove.CompressedVideo", "jsonschema", json.dumps(schema).encode())
            ch = w.register_channel("/camera/video", "json", sid)
            for k, data in enumerate(packets):
                t = START + k * STEP
                msg = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "cam",
                       "data": base64.b64encode(data).decode(), "format": fmt}
                w.add_message(ch, t, json.dumps(msg).encode(), t)
            w.finish()
    elif writer == "ros1":
        # ROS 1 foxglove_msgs/CompressedVideo, serialized by rosbags, with the plain mcap writer.
        from mcap.writer import Writer
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(get_types_from_msg(FOXGLOVE_VIDEO_MSG, "foxglove_msgs/msg/CompressedVideo"))
        Video = ts.types["foxglove_msgs/msg/CompressedVideo"]
        Time = ts.types["builtin_interfaces/msg/Time"]
        with open(path, "wb") as f:
            w = Writer(f)
            w.start()
            sid = w.register_schema("foxglove_msgs/CompressedVideo", "ros1msg",
                                    b"time timestamp\nstring frame_id\nuint8[] data\nstring format\n")
            ch = w.register_channel("/camera/video", "ros1", sid)
            for k, data in enumerate(packets):
                t = START + k * STEP
                m = Video(timestamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam",
                          data=np.frombuffer(data, dtype=np.uint8), format=fmt)
                w.add_message(ch, t, ts.serialize_ros1(m, Video.__msgtype__), t)
            w.finish()
    elif writer == "compressed_image":
        # H.264 in a ROS 2 sensor_msgs/msg/CompressedImage (format "h264"), by rosbags.
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS2_HUMBLE)
        Comp = ts.types["sensor_msgs/msg/CompressedImage"]
        Hdr = ts.types["std_msgs/msg/Header"]
        Time = ts.types["builtin_interfaces/msg/Time"]
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
            conn = wr.add_connection("/camera/video", Comp.__msgtype__, typestore=ts)
            for k, data in enumerate(packets):
                t = START + k * STEP
                hdr = Hdr(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam")
                msg = Comp(header=hdr, format=fmt, data=np.frombuffer(data, dtype=np.uint8))
                wr.write(conn, t, ts.serialize_cdr(msg, Comp.__msgtype__))
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        ts = get_typestore(Stores.ROS2_HUMBLE)
        ts.register(get_types_from_msg(FOXGLOVE_VIDEO_MSG, "foxglove_msgs/msg/CompressedVideo"))
        Video = ts.types["foxglove_msgs/msg/CompressedVideo"]
        Time = ts.types["builtin_interfaces/msg/Time"]
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
            conn = wr.add_connection("/camera/video", Video.__msgtype__, typestore=ts)
            for k, data in enumerate(packets):
                if data is None:
                    continue
                t = START + k * STEP
                msg = Video(timestamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="cam",
                            data=np.frombuffer(data, dtype=np.uint8), format=fmt)
                wr.write(conn, t, ts.serialize_cdr(msg, Video.__msgtype__))


# The frames a damaged or lost packet reaches: skipped, each with a warning, up to the next
# keyframe (the rest are FFmpeg's).
SKIPPED = {
    # The damaged packet and every frame after it, to the keyframe at 20.
    "h264_damaged": range(13, 20),
    # The frames after the lost one.
    "h264_missing": range(14, 20),
    "h265_missing": range(14, 20),
    # From the first unit whose order hint shows the gap (unit 4 shows order hint 4 again).
    "av1_missing": range(4, 10),
    "av1_lost_hidden": range(6, 10),
}


def write_video(out, expected, cases):
    fmt_of = {"h264": "h264", "hevc": "h265", "libdav1d": "av1", "vp9": "vp9"}
    for name, (enc, dec, options, (w, h), n, writer) in VIDEO.items():
        packets = encode(enc, [scene(i, w, h) for i in range(n)], options)
        variants = {name: packets}
        if name == "h264_high":
            # A recording that starts between keyframes (its first 3 messages are P-frames of a
            # GOP whose keyframe was not recorded), and one with a damaged packet.
            variants["h264_midgop"] = packets[7:]
            damaged = list(packets)
            bad = damaged[13]
            damaged[13] = bad[: len(bad) // 2] + bytes(len(bad) - len(bad) // 2)
            variants["h264_damaged"] = damaged
            # A lost P-frame (message 13 never recorded): FFmpeg conceals it; ghlog must not.
            variants["h264_missing"] = [p if k != 13 else None for k, p in enumerate(packets)]
        if name == "av1":
            # A lost AV1 unit (message 3 never recorded; SVT-AV1's random access: unit 4 shows
            # again the hidden frame of order hint 4, where 3 was due). Here unit 3 is a leaf
            # nothing refers to, but AV1's headers do not say so: the frames from unit 4 to the
            # keyframe are skipped, as after a lost H.264 reference.
            variants["av1_missing"] = [p if k != 3 else None for k, p in enumerate(packets)]
            # A lost unit that held a hidden frame (message 5): unit 6 shows that frame's slot
            # again, which holds an older frame (FFmpeg would show it: 13.9 dB).
            variants["av1_lost_hidden"] = [p if k != 5 else None for k, p in enumerate(packets)]
        if name == "h265_main":
            # A lost P-frame in H.265: FFmpeg 5.1 makes the missing picture up; ghlog must not.
            variants["h265_missing"] = [p if k != 13 else None for k, p in enumerate(packets)]
        if name == "h265_open_gop":
            # A recording that starts at a CRA (message 7): its RASL pictures refer to pictures
            # before the recording, and FFmpeg drops them; one note, as before a first keyframe.
            variants["h265_open_gop_cra_start"] = [None] * 7 + packets[7:]
        if name == "h264_main":
            # The same stream in the other encodings Foxglove defines it, and as a
            # CompressedImage whose format says h264.
            for other in ("json", "ros1", "compressed_image"):
                variants[f"h264_main_{other}"] = packets
        for vname, pk in variants.items():
            kind = next((o for o in ("json", "ros1", "compressed_image") if vname.endswith(o)), writer)
            path = out / (vname if kind in ("ros2", "compressed_image") else f"{vname}.mcap")
            write_video_log(path, kind, fmt_of[dec], pk)
            ref = reference_decode(dec, pk)
            case = {"kind": "video", "path": path.name, "frames": sum(p is not None for p in pk), "skipped": 0,
                    "notes": 0}
            if vname == "h264_midgop":
                # Messages before the first keyframe give no frame, with one note.
                first_key = 3
                for k in range(first_key):
                    ref.pop(k, None)
                case.update(frames=len(pk) - first_key, notes=1)
            if vname == "h265_open_gop_cra_start":
                case.update(frames=len(ref), notes=1)
            # Frames the damage reaches, each skipped with a warning, up to the next keyframe.
            skipped = SKIPPED.get(vname, range(0))
            for k in skipped:
                ref.pop(k, None)
            case.update(frames=case["frames"] - len(skipped), skipped=len(skipped))
            for k, img in ref.items():
                expected[f"{vname}|{START + k * STEP}"] = img
            cases[vname] = case


def cmd_write(out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    expected, cases = {}, {}
    write_raw(out, expected, cases)
    write_video(out, expected, cases)
    np.savez(out / "expected.npz", **expected)
    (out / "cases.json").write_text(json.dumps(cases, indent=1))


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def read_png(path):
    """A PNG as stored, 8 or 16 bit (Pillow reads 16-bit colour as 8 bit), as RGB."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img[:, :, ::-1] if img.ndim == 3 else img


def cmd_check(d, out):
    d, out = Path(d), Path(out)
    expected = np.load(d / "expected.npz")
    cases = json.loads((d / "cases.json").read_text())
    for name, case in cases.items():
        lines = [json.loads(l) for l in (out / name / "manifest.jsonl").read_text().splitlines() if l]
        got = {l["log_time_ns"]: out / name / l["file"] for l in lines}
        want = {int(k.split("|")[1]): k for k in expected.files if k.split("|")[0] == name}
        if sorted(got) != sorted(want):
            missing = sorted(set(want) - set(got))
            extra = sorted(set(got) - set(want))
            raise SystemExit(f"{name}: frames differ: missing {missing[:5]}, unexpected {extra[:5]}")
        worst = float("inf")
        for t, key in want.items():
            img = read_png(got[t])
            ref = expected[key]
            if img.shape != ref.shape:
                raise SystemExit(f"{name} at {t}: {img.shape} {img.dtype} against {ref.shape} {ref.dtype}")
            if case["kind"] == "raw":
                diff = np.abs(img.astype(np.int64) - ref.astype(np.int64))
                scale = 257 if ref.dtype == np.uint16 else 1
                if diff.max() > scale or diff.mean() > 0.05 * scale:
                    raise SystemExit(f"{name} at {t}: max difference {diff.max()}, mean {diff.mean():.4f} from OpenCV")
                worst = min(worst, psnr(img // scale, ref // scale) if scale > 1 else psnr(img, ref))
            else:
                p = psnr(img, ref)
                if p < 40:
                    raise SystemExit(f"{name} at {t}: {p:.1f} dB against FFmpeg's decode")
                worst = min(worst, p)
        print(f"{name}: {len(want)} frames, worst PSNR {worst:.1f} dB")


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        cmd_write(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "check":
        cmd_check(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main()
