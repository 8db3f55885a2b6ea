"""What every benchmark script shares: its command line, the record of the machine, peak memory,
quantiles, the appearance check of accepted samples."""

from __future__ import annotations

import argparse
import platform
import resource
from pathlib import Path

import numpy as np

from artiaug.io.dataset import load_object
from artiaug.render import colour_change, part_colours, textured_materials


def parser(doc: str | None) -> argparse.ArgumentParser:
    """The ``--data DATASET --out FILE.json`` command line; a script may add its own options."""
    out = argparse.ArgumentParser(description=doc)
    out.add_argument("--data", type=Path, required=True, help="PartNet-Mobility dataset/ folder")
    out.add_argument("--out", type=Path, required=True, help="JSON file to write")
    return out


def machine(**extra: object) -> dict:
    """Python version and processor, and whatever else the script records about the machine."""
    return {"python": platform.python_version(), "processor": platform.processor() or platform.machine(), **extra}


def peak_rss_mb(who: int = resource.RUSAGE_SELF) -> float:
    """Peak resident memory of this process (or of its largest child, ``RUSAGE_CHILDREN``), MB."""
    return round(resource.getrusage(who).ru_maxrss / 1024, 1)


def quantiles(values: list[float]) -> dict[str, float]:
    """Median, 95th percentile and maximum of ``values``, to 5 decimals (empty where there are none)."""
    if not len(values):
        return {}
    return {"median": round(float(np.median(values)), 5), "p95": round(float(np.percentile(values, 95)), 5),
            "max": round(float(np.max(values)), 5)}


def appearance(data: Path, run: Path, samples: list[dict]) -> tuple[dict[str, float], list[str]]:
    """The appearance check of every accepted sample of ``samples`` (``report.json`` records; each in
    ``run/<name>``) against its reference in ``data``: name -> the largest change of a link's mean
    colour over three views, of 255 (:func:`artiaug.render.colour_change`), and the samples that lack
    a texture their reference has."""
    references: dict[str, tuple] = {}
    change, missing = {}, []
    for s in (s for s in samples if s["passed"]):
        if s["reference"] not in references:
            reference = load_object(data / s["reference"])
            references[s["reference"]] = (part_colours(reference), textured_materials(reference))
        colours, textured = references[s["reference"]]
        sample = load_object(run / s["name"])
        change[s["name"]] = colour_change(colours, sample)
        if not textured <= textured_materials(sample):
            missing.append(s["name"])
    return change, missing
