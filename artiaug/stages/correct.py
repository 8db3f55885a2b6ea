"""The correct stage: the rejected samples of an earlier ``sample --no-correct`` run, corrected."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

from artiaug.settings import Settings
from artiaug.stages import Progress
from artiaug.stages.sample import ReferenceState, SampleRecord, attempt, read_report, reference_state, write_report


def correct_samples(work: Path, references: dict[str, Path], out: Path, settings: Settings,
                    mode: str = "synchronized", progress: Progress | None = None) -> list[SampleRecord]:
    """Correct the rejected samples of an earlier ``sample`` run in ``out`` (one made with correction
    off, or with other correction settings): each is drawn again from its seed, reference and attempt
    index and goes through :func:`attempt` with ``settings.correct``; the report is rewritten."""
    out = Path(out)
    report = read_report(out)
    records = list(report.samples)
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
    write_report(out, replace(report, samples=records))
    shutil.rmtree(out / ".staging", ignore_errors=True)
    return records
