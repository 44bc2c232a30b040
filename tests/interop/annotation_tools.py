"""The real annotation tools against ghlog's exports, for crates/ghlog/tests/e2e/annotation_tools.rs.

    python annotation_tools.py check-cvat CVAT_DIR LABELS_DIR
        (in .venv-datumaro) datumaro reads CVAT_DIR as `voc_segmentation`; every item's class
        masks must equal LABELS_DIR/<name>.png (ghlog class ids; 255 = background) pixel for
        pixel. Prints {"items": N, "pixels": P} as JSON.

    python annotation_tools.py label-studio-round-trip LS_DIR WORK_DIR
        (in .venv-labelstudio) starts Label Studio on 127.0.0.1 with a fresh data directory,
        creates a project with LS_DIR/config.xml, imports LS_DIR/tasks.json, annotates every
        task through the API with its prediction (the first task's after painting a 16x16
        square of the last class with Label Studio's own RLE encoder), exports the project as
        JSON to WORK_DIR/export.json and writes the masks expected back to
        WORK_DIR/expected/<log_time_ns>.png. Prints {"tasks": N, "changed": name} as JSON.
"""

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
from PIL import Image


def check_cvat(cvat_dir, labels_dir):
    import datumaro as dm

    ds = dm.Dataset.import_from(cvat_dir, "voc_segmentation")
    cats = ds.categories()[dm.AnnotationType.label]
    names = [c.name for c in cats.items]
    targets = [n for n in names if n != "background"]
    items = pixels = 0
    for item in ds:
        want = np.array(Image.open(Path(labels_dir) / f"{item.id}.png"))
        got = np.full(want.shape, 255, dtype=np.uint8)
        for a in item.annotations:
            if a.type != dm.AnnotationType.mask:
                continue
            name = names[a.label]
            if name == "background":
                continue
            got[a.image.astype(bool)] = targets.index(name)
        if not np.array_equal(got, want):
            bad = np.argwhere(got != want)[0]
            sys.exit(f"{item.id}: datumaro reads {got[tuple(bad)]} at {tuple(bad)}, ghlog wrote {want[tuple(bad)]}")
        h, w = want.shape
        if item.media is None or item.media.data.shape[:2] != (h, w):
            sys.exit(f"{item.id}: no image of {w}x{h}")
        items += 1
        pixels += want.size
    print(json.dumps({"items": items, "pixels": int(pixels), "labels": names}))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def label_studio_round_trip(ls_dir, work_dir):
    from label_studio_sdk.converter.brush import decode_rle, encode_rle

    ls_dir, work = Path(ls_dir).resolve(), Path(work_dir).resolve()
    work.mkdir(parents=True, exist_ok=True)
    port = free_port()
    token = "ghlog0test0token0000000000000000000000000"
    env = dict(
        os.environ,
        LATEST_VERSION_CHECK="false",
        SENTRY_DSN="",
        LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED="true",
        LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT=str(ls_dir.parent),
    )
    log = open(work / "label-studio.log", "w")
    server = subprocess.Popen(
        [sys.executable, "-m", "label_studio.server", "start", "--no-browser",
         "--data-dir", str(work / "data"), "--internal-host", "127.0.0.1", "-p", str(port),
         "--host", f"http://127.0.0.1:{port}", "--username", "ghlog@example.com",
         "--password", "ghlog-test-pw", "--user-token", token, "--enable-legacy-api-token"],
        env=env, stdout=log, stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"

    def api(method, path, body=None):
        req = urllib.request.Request(
            base + path, method=method,
            data=None if body is None else json.dumps(body).encode(),
            headers={"Authorization": f"Token {token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=60) as r:
            text = r.read()
        return json.loads(text) if text else None

    try:
        for _ in range(240):
            if server.poll() is not None:
                sys.exit(f"Label Studio exited ({server.returncode}); see {work / 'label-studio.log'}")
            try:
                api("GET", "/api/projects")
                break
            except Exception:
                time.sleep(0.5)
        else:
            sys.exit("Label Studio did not answer within 120 s")
        config = (ls_dir / "config.xml").read_text()
        project = api("POST", "/api/projects", {"title": "ghlog round trip", "label_config": config})
        pid = project["id"]
        # Label Studio serves local files only from a local storage of the project.
        api("POST", "/api/storages/localfiles", {
            "project": pid, "title": "ghlog export", "path": str(ls_dir), "use_blob_urls": False,
        })
        tasks = json.loads((ls_dir / "tasks.json").read_text())
        api("POST", f"/api/projects/{pid}/import", tasks)
        stored = api("GET", f"/api/tasks?project={pid}&page_size=1000")
        stored = stored["tasks"] if isinstance(stored, dict) else stored
        if len(stored) != len(tasks):
            sys.exit(f"imported {len(stored)} tasks of {len(tasks)}")
        (work / "expected").mkdir(exist_ok=True)
        changed = None
        for k, task in enumerate(sorted(stored, key=lambda t: t["id"])):
            data = task["data"]
            full = api("GET", f"/api/tasks/{task['id']}")
            preds = full.get("predictions") or []
            if not preds:
                sys.exit(f"task {task['id']}: the prediction did not survive the import")
            result = preds[-1]["result"]
            w, h = result[0]["original_width"], result[0]["original_height"]
            labels = [r["value"]["brushlabels"][0] for r in result]
            classes = [l for l in ["plant", "artificial_object", "ground"]]
            expected = np.full((h, w), 255, dtype=np.uint8)
            for r in result:
                m = decode_rle(r["value"]["rle"]).reshape(h, w, 4)[:, :, 3] > 127
                expected[m] = classes.index(r["value"]["brushlabels"][0])
            if k == 0:
                # A person paints a square of the last class over whatever was there.
                last = classes[-1]
                square = np.zeros((h, w), dtype=bool)
                square[4:20, 4:20] = True
                for r in result:
                    m = decode_rle(r["value"]["rle"]).reshape(h, w, 4)[:, :, 3] > 127
                    if r["value"]["brushlabels"][0] != last:
                        m &= ~square
                    else:
                        m |= square
                    r["value"]["rle"] = encode_rle(np.repeat((m * 255).astype(np.uint8).ravel(), 4))
                if last not in labels:
                    result.append({
                        "from_name": "tag", "to_name": "image", "type": "brushlabels",
                        "original_width": w, "original_height": h, "image_rotation": 0,
                        "value": {"format": "rle", "brushlabels": [last],
                                  "rle": encode_rle(np.repeat((square * 255).astype(np.uint8).ravel(), 4))},
                    })
                expected[square] = classes.index(last)
                changed = data["ghlog_name"]
            api("POST", f"/api/tasks/{task['id']}/annotations", {"result": result})
            Image.fromarray(expected).save(work / "expected" / f"{data['ghlog_log_time_ns']}.png")
        exported = api("GET", f"/api/projects/{pid}/export?exportType=JSON")
        (work / "export.json").write_text(json.dumps(exported))
        # The images are served to the labelling interface from the export directory.
        first = stored[0]["data"]["image"]
        with urllib.request.urlopen(urllib.request.Request(
                base + first, headers={"Authorization": f"Token {token}"}), timeout=60) as r:
            served = r.read()
        name = first.rsplit("/", 1)[-1]
        if served != (ls_dir / "images" / name).read_bytes():
            sys.exit(f"Label Studio serves other bytes for {first}")
        print(json.dumps({"tasks": len(stored), "changed": changed}))
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()


if __name__ == "__main__":
    cmd, *args = sys.argv[1:]
    {"check-cvat": check_cvat, "label-studio-round-trip": label_studio_round_trip}[cmd](*args)
