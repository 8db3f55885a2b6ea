"""The correct stage: the rejected samples of an earlier ``sample --no-correct`` run, corrected."""

from __future__ import annotations

import shutil
from pathlib import Path

from artiaug.errors import ArtiaugError
from artiaug.io.workfolder import REPORT_FILE, read_json, write_json
from artiaug.settings import Settings
from artiaug.stages import Progress
from artiaug.stages.sample import ReferenceState, SampleRecord, attempt, reference_state


def correct_samples(work: Path, references: dict[str, Path], out: Path, settings: Settings,
                    mode: str = "synchronized", progress: Progress | None = None) -> list[SampleRecord]:
    """Correct the rejected samples of an earlier ``sample`` run in ``out`` (one made with correction
    off, or with other correction settings): each is drawn again from its seed, reference and attempt
    index and goes through :func:`attempt` with ``settings.correct``; the report is rewritten."""
    out = Path(out)
    if not (out / REPORT_FILE).is_file():
        raise ArtiaugError(f"no {REPORT_FILE} of a sample run", path=out, fix="run 'artiaug sample' first")
    report = read_json(out / REPORT_FILE)
    try:
        records = [SampleRecord(**r) for r in report.get("samples", [])]
    except TypeError as exc:
        raise ArtiaugError(f"the report was written by another version of artiaug ({exc})", path=out / REPORT_FILE,
                           fix="sample again into a new folder") from None
    states: dict[str, ReferenceState] = {}
    for i, record in enumerate(records):
        if record.passed or record.mode != mode or record.reference not in references:
            continue
        if progress:
            progress(record.name)
        if record.reference not in states:
            states[record.reference] = reference_state(work, record.reference, references[record.reference], mode,
                                                        settings)
        records[i] = attempt(states[record.reference], record.attempt, record.name, out, settings)
    write_json(out / REPORT_FILE, {**report, "samples": records})
    shutil.rmtree(out / ".staging", ignore_errors=True)
    return records
