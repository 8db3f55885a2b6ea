"""Benchmark: ``augment`` with default settings on every category a user could bring.

For every shared category with at least 3 objects in one kinematic group, and
every demo category, runs ``artiaug augment`` as a user would: in its own
process, with default settings (an empty settings file: no category file is
read), 5 shots where the group has 5, 8 accepted samples asked per shot, seed 0.
Records for each: the exit code ("timeout" past ``--timeout``, with the
samples delivered by then), the time, the last lines of the output when it
failed, attempts, accepted (of attempts, after correction), first-try
passes, rejections by check, pieces per object, and the pieces whose transfer
was flagged (topped up from few samples) or left empty. Results are written
after each category, so a run cut short keeps what it measured.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from harness import machine, parser

from artiaug.demo import DEMO_CATEGORIES
from artiaug.stages.ingest import ingest


def shared_categories(data: Path, work: Path, least: int = 3) -> list[str]:
    """The categories of ``data`` whose largest kinematic group has at least ``least`` objects."""
    counts: dict[str, int] = {}
    for meta in sorted(Path(data).glob("*/meta.json")):
        category = json.loads(meta.read_text()).get("model_cat")
        if category:
            counts[category] = counts.get(category, 0) + 1
    out = []
    for category in sorted(c for c, n in counts.items() if n >= least):
        record = ingest(data, category, work / category / "ingest")
        if max((len(g.members) for g in record.groups), default=0) >= least:
            out.append(category)
    return out


def _decomposition(work: Path) -> dict:
    record = json.loads((work / "decompose.json").read_text())
    pieces: dict[str, int] = {}
    for link in record["links"]:
        pieces[link["object_id"]] = pieces.get(link["object_id"], 0) + link["pieces"]
    return {"pieces_per_object": pieces,
            "transfers": len(record["transfers"]),
            "flagged_pieces": sum(len(t["flagged"]) for t in record["transfers"]),
            "empty_pieces": sum(len(t["empty"]) for t in record["transfers"]),
            "label_agreement": record.get("label_agreement")}


def run(category: str, data: Path | None, work: Path, per_shape: int, shots: int, timeout: float) -> dict:
    """One ``augment`` run of ``category`` (``data`` None: the demo objects), stopped after ``timeout``
    seconds (its ``rc`` then "timeout", with the samples it had delivered) -> its record."""
    defaults = work / "defaults.toml"
    work.mkdir(parents=True, exist_ok=True)
    defaults.write_text("# default settings: no category file\n")
    command = [str(Path(sys.executable).with_name("artiaug")), "augment", *([str(data)] if data else []),
               "--category", category, "--out", str(work / "out"), "--work", str(work / "work"),
               "--settings", str(defaults), "--per-shape", str(per_shape), "--shots", str(shots),
               "--seed", "0", "--device", "cpu", "--force"]
    shutil.rmtree(work / "out", ignore_errors=True)  # samples are measured from scratch; training may resume
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "COLUMNS": "120"},
                              timeout=timeout)
        rc: int | str = done.returncode
        tail = (done.stdout + done.stderr).strip().splitlines()[-8:]
    except subprocess.TimeoutExpired as stopped:
        rc = "timeout"
        tail = [str(stopped)]
    entry: dict = {"data": "shared" if data else "demo", "rc": rc, "seconds": round(time.perf_counter() - start, 1)}
    if rc != 0:
        entry["output_tail"] = tail
        entry["delivered_before_stop"] = sum((p / "mobility.urdf").is_file() for p in (work / "out").glob("*-[0-9]*"))
    report = work / "out" / "report.json"
    if report.is_file():
        summary = json.loads(report.read_text()).get("summary", {})
        attempted = summary.get("attempted", 0)
        entry.update(shots=summary.get("shots"), attempts=attempted, accepted=summary.get("passed"),
                     first_try=summary.get("first_try"), corrected=summary.get("corrected"),
                     trimmed=summary.get("trimmed"), rejected_by=summary.get("reasons"),
                     validity_after_correction=round(summary.get("passed", 0) / max(attempted, 1), 4),
                     first_try_validity=round(summary.get("first_try", 0) / max(attempted, 1), 4),
                     stage_seconds={k: round(v, 1) for k, v in summary.get("stage_seconds", {}).items()})
    if (work / "work" / "decompose.json").is_file():
        entry.update(_decomposition(work / "work"))
    return entry


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--work", type=Path, default=Path("work/bench-categories"))
    cli.add_argument("--per-shape", type=int, default=8)
    cli.add_argument("--shots", type=int, default=5)
    cli.add_argument("--categories", default=None,
                     help="shared categories to run, '' for none (default: every one that qualifies)")
    cli.add_argument("--demo", default=",".join(DEMO_CATEGORIES), help="demo categories to run")
    cli.add_argument("--timeout", type=float, default=1200.0, help="seconds one category may run")
    cli.add_argument("--update", action="store_true",
                     help="keep the other categories of an existing --out file (same per-shape and shots)")
    args = cli.parse_args()
    shared = ([c for c in args.categories.split(",") if c] if args.categories is not None
              else shared_categories(args.data, args.work))
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
                    "per_shape": args.per_shape, "shots": args.shots, "categories": {}}
    if args.update and args.out.is_file():
        previous = json.loads(args.out.read_text())
        if (previous.get("per_shape"), previous.get("shots")) == (args.per_shape, args.shots):
            result["categories"] = previous["categories"]
    todo = [(c, args.data) for c in shared] + [(c, None) for c in args.demo.split(",") if c]
    for category, data in todo:
        key = category if data else f"{category} (demo)"
        result["categories"][key] = run(category, data, args.work / key.replace(" ", "-"), args.per_shape,
                                        args.shots, args.timeout)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
