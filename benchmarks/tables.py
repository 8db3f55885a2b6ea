"""The tables of the README and of ``docs/experiments.md``, generated from the benchmark files.

``python benchmarks/tables.py`` rewrites each table between its two marker comments;
``python benchmarks/tables.py --check`` only reports (exit status 1) the tables that disagree
with their files, as ``tests/test_docs.py`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def markers(name: str) -> tuple[str, str]:
    """The two comments that enclose the table ``name``."""
    return f"<!-- {name} table: benchmarks/tables.py -->", f"<!-- end of {name} table -->"


def results_table(path: Path = RESULTS / "correct.json") -> str:
    """The README's headline: what a user gets from each category, ours beside random scaling."""
    data = json.loads(path.read_text())
    rows = ["| category | settings | accepted | ours: first try | ours: after correction "
            "| random scaling: after correction | correction s, median | APD x10^2, ours / scaling / shots |",
            "|---|---|---|---|---|---|---|---|"]
    for category, entry in data["categories"].items():
        ours, scaling = entry["ours"], entry.get("scaling")
        settings = "tuned" if entry["settings_file"] else "defaults"
        if entry.get("data") == "demo":
            settings += ", demo objects"
        theirs = "-" if scaling is None else f"{scaling['validity_after_correction']:.1%}"
        apd = " / ".join(f"{v:.3f}" for v in (ours["apd_x100_accepted_mean"], *(
            () if scaling is None else (scaling["apd_x100_accepted_mean"],)), entry["apd_x100_references_mean"]))
        rows.append(f"| {category} | {settings} | {ours['accepted']} of {data['per_shape'] * len(entry['shots'])} "
                    f"| {ours['first_try_validity']:.1%} | **{ours['validity_after_correction']:.1%}** | {theirs} "
                    f"| {ours['correct_s_all'].get('median', 0):.2f} | {apd} |")
    return "\n".join(rows)


def correction_table(path: Path = RESULTS / "correct.json") -> str:
    """Correction in full, per category and method (``docs/experiments.md``)."""
    data = json.loads(path.read_text())
    asked = data["per_shape"]
    rows = ["| category (settings) | method | attempts | accepted | first try | after correction "
            "| APD x10^2 (accepted) | correction s: median of all; median / p95 of corrected "
            "| deformation kept by correction, median (min) | Chamfer moved, median (share of diagonal) "
            "| range over the reference's, median (min) | drawn range kept, median (min) "
            "| draws lifted off a seat; accepted apart (worst) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for category, entry in data["categories"].items():
        tuned = "tuned" if entry["settings_file"] else "defaults"
        if entry.get("data") == "demo":
            tuned += ", demo objects"
        for method in ("ours", "scaling"):
            if method not in entry:
                continue
            m = entry[method]
            spent, every = m["correct_s_corrected"], m["correct_s_all"]
            kept, share, moved = m["range_kept"], m["correction_retreat_scale"], m["correction_chamfer"]
            drawn = m.get("drawn_range_kept", {})
            rows.append(f"| {category} ({tuned}) | {method} | {m['attempts']} "
                        f"| {m['accepted']} of {asked * len(entry['shots'])} | {m['first_try_validity']:.1%} "
                        f"| **{m['validity_after_correction']:.1%}** | {m['apd_x100_accepted_mean']:.4f} "
                        f"| {every.get('median', 0):.2f}; {spent.get('median', 0):.2f} / {spent.get('p95', 0):.2f} "
                        f"| {share.get('median', 1):.2f} ({share.get('min', 1):.2f}) | {moved.get('median', 0):.3f} "
                        f"| {kept.get('median', 0):.2f} ({kept.get('min', 0):.2f}) "
                        f"| {drawn.get('median', 0):.2f} ({drawn.get('min', 0):.2f}) "
                        f"| {m['first_try_failed_seat']}; {m['accepted_apart']} "
                        f"({m['seat_gap_worst'].get('max', 0):.2%}) |")
    return "\n".join(rows)


def categories_table(path: Path = RESULTS / "categories.json") -> str:
    """``augment`` with default settings on every category (``docs/experiments.md``)."""
    data = json.loads(path.read_text())
    rows = ["| category | rc | minutes | shots | attempts | accepted | first try | after correction "
            "| rejected by check | pieces per object, median (max) | pieces flagged / empty in transfer |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, e in data["categories"].items():
        pieces = sorted(e.get("pieces_per_object", {}).values())
        spread = f"{pieces[len(pieces) // 2]} ({pieces[-1]})" if pieces else "-"
        reasons = ", ".join(f"{k} {v}" for k, v in (e.get("rejected_by") or {}).items()) or "-"
        first, after = e.get("first_try_validity"), e.get("validity_after_correction")
        rows.append(f"| {name} | {e['rc']} | {e['seconds'] / 60:.1f} | {len(e.get('shots') or [])} "
                    f"| {e.get('attempts', '-')} | {e.get('accepted', e.get('delivered_before_stop', '-'))} "
                    f"| {'-' if first is None else f'{first:.1%}'} | {'-' if after is None else f'**{after:.1%}**'} "
                    f"| {reasons} | {spread} | {e.get('flagged_pieces', '-')} / {e.get('empty_pieces', '-')} |")
    return "\n".join(rows)


def simulators_table(mjcf: Path = RESULTS / "mjcf.json", genesis: Path = RESULTS / "genesis.json",
                     augment: Path = RESULTS / "augment.json") -> str:
    """MJCF export and the Genesis load check, on the shared objects and on samples (``docs/experiments.md``)."""
    m, g, a = (json.loads(p.read_text()) for p in (mjcf, genesis, augment))
    rows = ["| check | shared objects (converted) | samples | cost |", "|---|---|---|---|"]
    rows.append(f"| `model.xml` compiles to what `mobility.urdf` does (`load_mjcf`) | {m['same_as_urdf']} of "
                f"{m['objects']} | {a['mjcf']['same_as_urdf']} of {a['mjcf']['of']} accepted Scissors "
                f"| {m['extra_s']['median']:.2f} s and {m['extra_bytes_median'] / 1e6:.1f} MB more per object, "
                "median |")
    rows.append(f"| `model.xml` rendered beside the asset, mean absolute difference below 3 of 255 "
                f"| {m['appearance_within_limit']} of {m['objects']} (median {m['appearance']['median']:.2f}, "
                f"worst {m['appearance']['max']:.2f}) | - | - |")
    o, s = g["originals"], g["samples"]
    rows.append(f"| Genesis {g['machine']['genesis']} load, joints and limits as filed, 600 steps per joint "
                f"finite (`load_genesis`) | {o['passed']} of {o['of']} | {s['passed']} of {s['of']} accepted Scissors "
                f"| {o['seconds_median']:.1f} s per object, median |")
    rows.append(f"| sweep animation (GIF, 24 frames of 192 px) | - | {a['animations']['count']} in the Scissors run "
                f"| {a['animations']['seconds_each']:.2f} s each |")
    return "\n".join(rows)


TABLES: dict[str, tuple[Path, Callable[[], str]]] = {
    "results": (ROOT / "README.md", results_table),
    "correction": (ROOT / "docs" / "experiments.md", correction_table),
    "categories": (ROOT / "docs" / "experiments.md", categories_table),
    "simulators": (ROOT / "docs" / "experiments.md", simulators_table),
}
"""Table name -> (the document that holds it, the function that writes it)."""


def rewrite(text: str, name: str, table: str) -> str:
    """``text`` with the table ``name`` between its markers replaced by ``table``."""
    begin, end = markers(name)
    if begin not in text or end not in text:
        raise KeyError(f"no {begin} ... {end} markers")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{table}\n{end}{tail}"


def stale() -> list[str]:
    """The tables whose document disagrees with their benchmark file, as "document: table"."""
    out = []
    for name, (doc, make) in TABLES.items():
        text = doc.read_text(encoding="utf-8")
        if rewrite(text, name, make()) != text:
            out.append(f"{doc.relative_to(ROOT)}: {name}")
    return out


def main() -> None:
    args = argparse.ArgumentParser(description=__doc__)
    args.add_argument("--check", action="store_true", help="report stale tables instead of rewriting them")
    if args.parse_args().check:
        if found := stale():
            sys.exit("stale tables (run python benchmarks/tables.py): " + ", ".join(found))
        return
    for name, (doc, make) in TABLES.items():
        doc.write_text(rewrite(doc.read_text(encoding="utf-8"), name, make()), encoding="utf-8")


if __name__ == "__main__":
    main()
