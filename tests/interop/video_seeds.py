#!/usr/bin/env python3
"""Seeds of the `video_units` fuzz target (scripts/fuzz-smoke.sh): short real streams made by
FFmpeg's encoders through PyAV, in the target's input form.

`video_seeds.py DIR` writes one file a stream: a byte that picks the codec (0 H.264, 1 H.265,
2 AV1, 3 VP9; plus 4: every other unit wanted, the others held), then each access unit as a
2-byte little-endian length and its bytes. The encoders and the scene are `cameras.py`'s:
x264 High and Constrained Baseline, x264 with B-frames, x265 Main and x265 with open groups of
pictures, SVT-AV1 (random access, hidden frames), libvpx VP9, 64x64, 12 frames, a keyframe
every 5.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cameras  # noqa: E402

X264 = "keyint=5:min-keyint=5:scenecut=0"
STREAMS = {
    # name: (codec byte, encoder, options)
    "h264_high": (0, "libx264", {"x264-params": X264 + ":bframes=0", "profile": "high"}),
    "h264_baseline": (0, "libx264", {"x264-params": X264 + ":bframes=0", "profile": "baseline"}),
    "h264_bframes": (0, "libx264", {"x264-params": X264 + ":bframes=2"}),
    "h265_main": (1, "libx265", {"x265-params": "keyint=5:min-keyint=5:scenecut=0:bframes=0:repeat-headers=1:log-level=error"}),
    # Open groups of pictures (CRA keyframes with RASL leading pictures), every other unit
    # wanted (4): the units held across a CRA.
    "h265_open_gop": (1 | 4, "libx265", {"x265-params": "keyint=5:min-keyint=5:scenecut=0:bframes=3:open-gop=1:"
                                                        "repeat-headers=1:log-level=error"}),
    "av1": (2, "libsvtav1", {"svtav1-params": "keyint=5:scd=0", "preset": "12"}),
    "vp9": (3, "libvpx-vp9", {"g": "5", "deadline": "realtime", "cpu-used": "8"}),
}


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    frames = [cameras.scene(i, 64, 64) for i in range(12)]
    for name, (pick, encoder, options) in STREAMS.items():
        seed = bytearray([pick])
        for unit in cameras.encode(encoder, frames, options):
            seed += len(unit).to_bytes(2, "little") + unit
        (out / name).write_bytes(bytes(seed))


if __name__ == "__main__":
    main()
