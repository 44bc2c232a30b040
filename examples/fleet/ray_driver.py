#!/usr/bin/env python3
"""Runs a ghlog manifest on Ray Core: one Ray task per shard, each shelling out to
`ghlog COMMAND ... --manifest M --shard-index I --shard-count N`. A shard that exits 75
(retryable: I/O, a lost mount) is retried by Ray (`retry_exceptions`); 65 (bad input) is not.
Optionally each log's labels are scored against hand labels (one task per log writing a score
partial) and the partials merged with `ghlog score merge`. Prints a JSON report on stdout.

With --cells N instead of --manifest it spreads a study's cells instead: task I runs
`ghlog experiment ARGS --cells-shard I --cell-count N -o WORK/cells-I` and the driver then
assembles the study with `ghlog experiment merge WORK/cells-* -o OUT` (--out). Each shard runs
the shared inference pass of the logs once for itself.

Without --address it starts a private single-node cluster on loopback in a fresh temporary
folder (RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 keeps every socket on 127.0.0.1, usage stats off,
an auth token file in that folder), and stops it at the end.

usage: ray_driver.py (--manifest M --shards N | --cells N --out DIR) [--ghlog CMD] [--address ADDR] [--num-cpus C]
                     [--retries R] [--work DIR] [--gt-template 'labels/{stem}' --topic TOPIC]
                     -- COMMAND ARGS...
example: ray_driver.py --manifest m.jsonl --shards 8 -- pseudolabel --models models.json
         ray_driver.py --cells 4 --out study/ -- experiment sources --models models.json \
             --train a.mcap --test b.mcap --gt labels/ --quick
"""
import argparse
import json
import os
import secrets
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RETRY, BAD_INPUT = 75, 65


class Retryable(Exception):
    """A shard exited 75."""


class BadInput(Exception):
    """A shard exited 65."""


def main() -> int:
    # The report is the only thing on stdout: Ray's own messages go to stderr.
    report_out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--manifest", type=Path,
                    help="the manifest `ghlog plan LOGS -o M --out-dir DIR` wrote")
    ap.add_argument("--shards", type=int,
                    help="how many shards (one Ray task each; `--shard-count`)")
    ap.add_argument("--cells", type=int, default=None,
                    help="spread an `experiment` command's cells over this many tasks")
    ap.add_argument("--out", type=Path, default=None,
                    help="with --cells: the merged study's directory")
    ap.add_argument("--ghlog", default="ghlog", help="the ghlog command (split like a shell)")
    ap.add_argument("--address", default=None, help="an existing cluster (default: a local one)")
    ap.add_argument("--num-cpus", type=int, default=None, help="task slots of the local cluster")
    ap.add_argument("--retries", type=int, default=3,
                    help="times a shard that exits 75 (worth retrying) is run again")
    ap.add_argument("--work", type=Path, default=None,
                    help="scratch directory of the run (Ray's temp dir, score partials)")
    ap.add_argument("--gt-template", default=None, help="hand labels of a log, `{stem}` replaced")
    ap.add_argument("--topic", default=None, help="the label topic to score")
    ap.add_argument("command", nargs=argparse.REMAINDER,
                    help="the ghlog command and its options, e.g. `pseudolabel --models M.json`")
    a = ap.parse_args()
    command = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not command:
        ap.error("give the ghlog command after `--`, e.g. `-- pseudolabel --models models.json`")
    if a.cells is not None:
        if command[0] != "experiment" or a.out is None or a.manifest is not None:
            ap.error("--cells runs `-- experiment ...` into --out, without --manifest")
        a.shards = a.cells
    elif a.manifest is None or a.shards is None:
        ap.error("give --manifest and --shards (or --cells and --out for an experiment)")
    manifest = a.manifest.resolve() if a.manifest else None
    work = (a.work or Path(tempfile.mkdtemp(prefix="ghlog-ray-"))).resolve()
    work.mkdir(parents=True, exist_ok=True)
    # Ray's own folder: fresh per run (`ray stop` leaves a pointer to a dead cluster behind), and
    # short, since its socket paths must fit in 107 bytes.
    ray_dir = Path(tempfile.mkdtemp(prefix="ghlog-ray-"))
    if a.address is None:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
        token = ray_dir / "auth-token"
        token.write_text(secrets.token_hex(16))
        os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    import ray  # noqa: E402  (after the environment is set)

    started = time.perf_counter()
    if a.address is None:
        ray.init(_temp_dir=str(ray_dir),
                 _node_ip_address="127.0.0.1", include_dashboard=False,
                 num_cpus=a.num_cpus, log_to_driver=False)
    else:
        ray.init(address=a.address, log_to_driver=False)
    ghlog = shlex.split(a.ghlog)
    attempts = work / "attempts"
    attempts.mkdir(exist_ok=True)

    @ray.remote
    def shard(i: int, n: int) -> dict:
        (attempts / f"{i}.{time.time_ns()}").touch()
        t = time.perf_counter()
        if a.cells is not None:
            sharding = ["--cells-shard", str(i), "--cell-count", str(n),
                        "-o", str(work / f"cells-{i}")]
        else:
            sharding = ["--manifest", str(manifest), "--shard-index", str(i),
                        "--shard-count", str(n)]
        p = subprocess.run(ghlog + command + sharding, capture_output=True, text=True)
        if p.returncode == RETRY:
            raise Retryable(f"shard {i}: {p.stderr.strip()[-2000:]}")
        if p.returncode == BAD_INPUT:
            raise BadInput(f"shard {i}: {p.stderr.strip()[-2000:]}")
        if p.returncode not in (0, 3):
            raise RuntimeError(f"shard {i} exited {p.returncode}: {p.stderr.strip()[-2000:]}")
        if a.cells is not None:
            return {"shard": i, "records": [], "seconds": time.perf_counter() - t}
        recs = [json.loads(line) for line in p.stdout.splitlines() if line.strip()]
        return {"shard": i, "records": recs, "seconds": time.perf_counter() - t}

    submitted = time.perf_counter()
    report_init_s = submitted - started
    refs = [shard.options(max_retries=a.retries, retry_exceptions=[Retryable]).remote(i, a.shards)
            for i in range(a.shards)]
    results, failed = [], []
    for i, r in enumerate(refs):
        try:
            results.append(ray.get(r))
        except ray.exceptions.RayTaskError as e:
            kind = "bad-input" if isinstance(e.cause, BadInput) else (
                "retry" if isinstance(e.cause, Retryable) else "error")
            failed.append({"shard": i, "failure": kind, "error": str(e.cause)[-2000:]})
    shards_done = time.perf_counter()
    entries = ([json.loads(line) for line in manifest.read_text().splitlines() if line.strip()]
               if manifest else [])
    name = command[0]
    report = {
        "logs": len(entries),
        "shards": a.shards,
        "retries": len(list(attempts.iterdir())) - a.shards,
        "failed": failed,
        "shard_seconds": [r["seconds"] for r in results],
        "init_seconds": report_init_s,
        "run_seconds": shards_done - submitted,
    }
    if a.cells is not None and not failed:
        merged = subprocess.run(ghlog + ["experiment", "merge",
                                         *[str(work / f"cells-{i}") for i in range(a.cells)],
                                         "-o", str(a.out), "--json"],
                                capture_output=True, text=True)
        if merged.returncode != 0:
            failed.append({"shard": None, "failure": "error", "error": merged.stderr[-2000:]})
        else:
            study = json.loads(merged.stdout)
            report["study"] = {"cells": len(study["cells"]), "out": str(a.out),
                               "table": str(a.out / "table.md")}
    if a.gt_template and a.topic and not failed:
        @ray.remote
        def partial(e: dict) -> str:
            out = Path(e["output"])
            rec = json.loads((out / f"{name}.result.json").read_text())
            stem = Path(e["path"]).stem
            part = work / "partials" / f"{e['index']:06}.json"
            part.parent.mkdir(exist_ok=True)
            subprocess.run(ghlog + ["score", "--gt", a.gt_template.format(stem=stem), "--pred",
                                    f"fused={out / rec['outputs'][0]}:{a.topic}",
                                    "--partial", str(part)],
                           check=True, capture_output=True, text=True)
            return str(part)

        parts = ray.get([partial.remote(e) for e in entries])
        merged = subprocess.run(ghlog + ["score", "merge", *parts, "--json"], check=True,
                                capture_output=True, text=True)
        report["score"] = json.loads(merged.stdout)
    ray.shutdown()
    shutil.rmtree(ray_dir, ignore_errors=True)
    report["seconds"] = time.perf_counter() - started
    json.dump(report, report_out, indent=2)
    report_out.write("\n")
    report_out.flush()
    if any(f["failure"] == "bad-input" for f in failed):
        return BAD_INPUT
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
