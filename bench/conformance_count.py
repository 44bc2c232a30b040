#!/usr/bin/env python3
"""How many files of the official MCAP conformance suite a ghlog binary reads as their JSON
specs say, as a user sees it: `ghlog info --json FILE` (exit 0, nothing on stderr, message
count, time range, per-topic counts, metadata and attachment counts) and `ghlog info --metadata
--json FILE` (every metadata record's name and values). For comparing two binaries:

    python bench/conformance_count.py SUITE_DIR --bin target/release/ghlog [--bin OTHER/ghlog]

SUITE_DIR holds the suite's `<Name>/<Name>-<variant>.mcap` files with their `.json` specs.
Prints, per binary, the files that agree and the first reason of each that does not, by kind.
The in-tree test (`crates/ghlog/tests/e2e/mcap_conformance.rs`) checks more (every message's bytes
and the record copy); this is the user's view, and runs against any binary.
"""
import argparse
import collections
import json
import re
import subprocess
from pathlib import Path


def field(record, name):
    return next(v for k, v in record["fields"] if k == name)


def expected(spec):
    topics, msgs, metadata, attachments = {}, [], [], 0
    for r in spec["records"]:
        t = r["type"]
        if t == "DataEnd":
            break
        if t == "Channel":
            topics[field(r, "id")] = field(r, "topic")
        elif t == "Message":
            msgs.append((topics[field(r, "channel_id")], int(field(r, "log_time"))))
        elif t == "Metadata":
            metadata.append((field(r, "name"), field(r, "metadata")))
        elif t == "Attachment":
            attachments += 1
    counts = collections.Counter(topic for topic, _ in msgs)
    times = [t for _, t in msgs]
    return {
        "message_count": len(msgs),
        "range": (min(times), max(times)) if times else (None, None),
        "counts": dict(counts),
        "metadata": metadata,
        "attachments": attachments,
    }


def verdict(binary, path, want):
    o = subprocess.run([binary, "info", "--json", path], capture_output=True, text=True)
    if o.returncode != 0 or o.stderr:
        first = o.stderr.strip().splitlines()[0] if o.stderr.strip() else ""
        # By kind: the file's name and offsets left out.
        kind = re.sub(r"`[^`]*\.mcap`", "FILE", first)
        kind = re.sub(r"byte \d+", "byte N", kind)
        return f"info exit {o.returncode}: {kind}"[:110]
    info = json.loads(o.stdout)
    if info["message_count"] != want["message_count"]:
        return "message count"
    if (info["start_ns"], info["end_ns"]) != want["range"]:
        return "time range"
    got = {c["topic"]: c["message_count"] for c in info["channels"] if c["message_count"]}
    if got != want["counts"]:
        return "per-topic counts"
    f = info["files"][0]
    if (f.get("metadata") or 0, f.get("attachments") or 0) != (len(want["metadata"]), want["attachments"]):
        return "metadata or attachment count"
    o = subprocess.run([binary, "info", "--metadata", "--json", path], capture_output=True, text=True)
    if o.returncode != 0 or o.stderr:
        return f"info --metadata exit {o.returncode}"
    got = [(r["name"], r["values"]) for r in json.loads(o.stdout)]
    if got != want["metadata"]:
        return "metadata records"
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("suite", type=Path)
    ap.add_argument("--bin", action="append", required=True)
    a = ap.parse_args()
    files = sorted(a.suite.glob("*/*.mcap"))
    for binary in a.bin:
        failures = collections.Counter()
        ok = 0
        for f in files:
            want = expected(json.loads(f.with_suffix(".json").read_text()))
            why = verdict(binary, f, want)
            if why is None:
                ok += 1
            else:
                failures[why] += 1
        print(f"{binary}: {ok} of {len(files)} files agree with their spec")
        for why, n in failures.most_common():
            print(f"  {n:4d}  {why}")


if __name__ == "__main__":
    main()
