"""Benchmark: accepted assets per minute of ``artiaug dataset`` over several shared categories at once, on one
process, a local process pool and Ray.

The categories (default Laptop, Bucket, Scissors, each with its settings file) are prepared once by a
first run (ingest, decompose, fine-tuning, synchronization; its samples are not counted). Then each
engine makes them from scratch into its own output folder, with the same seed, shots and samples
per shot, without animations: one process (``--jobs 1``), a pool (``--jobs J``) and Ray (``--ray
--jobs J``, a local runtime of J CPUs). Records for each: wall time, sampling time (from the first
category's bases to the last attempt), attempts and accepted assets, accepted per minute of
sampling and per core, the ratio to one process, Ray's time against the pool's, the peak resident
memory of each worker, and whether its assets and index are the same, file for file, as one
process's.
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

from artiaug.stages.dataset import digests

ENGINES = {"one process": ["--jobs", "1"], "pool": ["--jobs", "{jobs}"], "ray": ["--ray", "--jobs", "{jobs}"]}


def run(data: Path, categories: str, out: Path, work: Path, per_shape: int, shots: int, extra: list[str]) -> dict:
    """One ``artiaug dataset`` run from scratch into ``out`` -> its wall time and ``report.json``."""
    shutil.rmtree(out, ignore_errors=True)
    command = [str(Path(sys.executable).with_name("artiaug")), "dataset", str(data), "--categories", categories,
               "--out", str(out), "--work", str(work), "--per-shape", str(per_shape), "--shots", str(shots),
               "--seed", "0", "--device", "cpu", "--no-animations", *extra]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "COLUMNS": "160"})
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stdout[-3000:]}{done.stderr[-3000:]}")
    return {"wall_s": round(time.perf_counter() - start, 1), "report": json.loads((out / "report.json").read_text())}


def main() -> None:
    cli = parser(__doc__)
    cli.add_argument("--work", type=Path, default=Path("work/bench-dataset"))
    cli.add_argument("--categories", default="Laptop,Bucket,Scissors")
    cli.add_argument("--per-shape", type=int, default=8)
    cli.add_argument("--shots", type=int, default=5)
    cli.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    args = cli.parse_args()
    work = args.work / "work"
    prepared = run(args.data, args.categories, args.work / "prepare", work, 1, args.shots, ["--jobs", str(args.jobs)])
    result: dict = {"benchmark": __doc__.splitlines()[0], "machine": machine(cpus=os.cpu_count()),
                    "categories": args.categories.split(","), "per_shape": args.per_shape, "shots": args.shots,
                    "jobs": args.jobs, "prepare_wall_s": prepared["wall_s"], "engines": {}}
    reference: dict[str, str] | None = None
    for name, options in ENGINES.items():
        out = args.work / name.replace(" ", "-")
        measured = run(args.data, args.categories, out, work, args.per_shape, args.shots,
                       [o.format(jobs=args.jobs) for o in options])
        report = measured["report"]
        found = digests(out)
        reference = reference or found
        cores = 1 if name == "one process" else args.jobs
        per_minute = report["assets"] / report["sampling_seconds"] * 60
        result["engines"][name] = {
            "wall_s": measured["wall_s"], "sampling_s": round(report["sampling_seconds"], 1),
            "attempts": sum(c["attempted"] for c in report["categories"]), "accepted": report["assets"],
            "accepted_per_min": round(per_minute, 2), "accepted_per_min_per_core": round(per_minute / cores, 2),
            "workers": len(report["workers"]), "worker_peak_mb": {
                "max": round(max(report["workers"].values()), 1), "median": round(sorted(report["workers"].values())[
                    len(report["workers"]) // 2], 1)},
            "same_as_one_process": found == reference}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    engines = result["engines"]
    one = engines["one process"]["sampling_s"]
    result["speedup_over_one_process"] = {n: round(one / e["sampling_s"], 2) for n, e in engines.items()}
    result["ray_over_pool_time"] = round(engines["ray"]["sampling_s"] / engines["pool"]["sampling_s"], 2)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
