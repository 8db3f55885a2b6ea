"""The README and docs/ agree with the benchmark files and the command line."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from typer.main import get_command

from artiaug.cli import app

ROOT = Path(__file__).resolve().parents[1]


def _tables():
    spec = importlib.util.spec_from_file_location("tables", ROOT / "benchmarks" / "tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_generated_table_matches_its_benchmark_file():
    assert _tables().stale() == [], "run python benchmarks/tables.py"


def test_a_changed_benchmark_number_makes_its_table_stale(tmp_path):
    tables = _tables()
    doc, make = tables.TABLES["results"]
    text = doc.read_text(encoding="utf-8")
    edited = text.replace("| Scissors |", "| Scissors (edited) |", 1)
    assert edited != text
    assert tables.rewrite(edited, "results", make()) == text


def test_the_readme_names_every_command_and_links_only_to_files_that_exist():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.encode()) < 12_000
    commands = set(get_command(app).commands)
    listed = set(re.findall(r"^\| `([a-z-]+)", readme, flags=re.MULTILINE))
    assert commands <= listed, f"commands missing from the README: {sorted(commands - listed)}"
    for target in re.findall(r"\]\(([^)#]+)", readme):
        assert (ROOT / target).exists(), target


def test_the_docs_link_only_to_files_that_exist():
    for doc in (ROOT / "docs").glob("*.md"):
        for target in re.findall(r"\]\(([^)#]+)", doc.read_text(encoding="utf-8")):
            assert (doc.parent / target).exists(), f"{doc.name}: {target}"
