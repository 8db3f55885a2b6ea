"""What every benchmark script shares: its command line, the record of the machine, peak memory."""

from __future__ import annotations

import argparse
import platform
import resource
from pathlib import Path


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
