"""The dataset command: several categories in one run, the same assets on any engine, resumable after a kill."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from artiaug.cli import app
from artiaug.io.dataset import load_object
from artiaug.stages.dataset import digests

runner = CliRunner()
ARTIAUG = str(Path(sys.executable).with_name("artiaug"))
CATEGORIES = ("Scissors", "Eyeglasses")
SHOTS, PER_SHAPE = 2, 3
TINY = "[augment]\nsheet = 1\nanimations = 0\n\n[train]\nepochs = 1\nmax_pairs = 16\n"


def _command(root: Path, out: str, *extra: str) -> list[str]:
    return [ARTIAUG, "dataset", "--categories", ",".join(CATEGORIES), "--shots", str(SHOTS), "--per-shape",
            str(PER_SHAPE), "--settings", str(root / "settings"), "--out", str(root / out), "--work",
            str(root / "work"), "--device", "cpu", *extra]


def _run(root: Path, out: str, *extra: str) -> subprocess.CompletedProcess:
    done = subprocess.run(_command(root, out, *extra), capture_output=True, text=True, timeout=900,
                          env={**os.environ, "ARTIAUG_CACHE": str(root / "cache"), "COLUMNS": "160"})
    assert done.returncode == 0, done.stdout + done.stderr
    return done


@pytest.fixture(scope="module")
def pooled(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two demo categories made on a pool of two workers (which also prepares their work folders)."""
    root = tmp_path_factory.mktemp("dataset")
    (root / "settings").mkdir()
    for category in CATEGORIES:
        (root / "settings" / f"{category}.toml").write_text(TINY)
    _run(root, "pool", "--jobs", "2")
    return root


def test_every_category_is_written_as_augment_writes_it_with_one_index_line_per_accepted_asset(pooled: Path):
    out = pooled / "pool"
    lines = [json.loads(line) for line in (out / "index.jsonl").read_text().splitlines()]
    assert len(lines) == len(CATEGORIES) * SHOTS * PER_SHAPE
    report = json.loads((out / "report.json").read_text())
    assert [c["category"] for c in report["categories"]] == list(CATEGORIES) and report["assets"] == len(lines)
    for category in report["categories"]:
        assert category["accepted"] == SHOTS * PER_SHAPE and not category["error"] and category["finished"]
        assert {"ingest", "train", "sync", "sample"} <= set(category["stage_seconds"])
        folder = out / category["category"]
        assert (folder / "README.md").is_file() and (folder / "settings.json").is_file()
        samples = json.loads((folder / "report.json").read_text())["samples"]
        assert sum(s["passed"] for s in samples) == SHOTS * PER_SHAPE
    for line in lines:
        asset = load_object(out / line["path"])
        assert asset.category == line["category"] and line["provenance"]["reference"] == line["reference"]
        assert [j["name"] for j in line["joints"]] == [j.name for j in asset.movable_joints()]
        for filed, joint in zip(line["joints"], asset.movable_joints(), strict=True):
            assert (filed["type"], filed["lower"], filed["upper"]) == (joint.type, joint.lower, joint.upper)
        np.testing.assert_allclose(line["bbox"], asset.bbox(), atol=1e-6)  # metres, as the OBJ files hold them
        assert line["code"] and line["validate"]["passed"] and line["seed"] == 0


def test_the_same_assets_and_index_from_one_process_a_pool_and_ray(pooled: Path):
    pytest.importorskip("ray")
    _run(pooled, "inline", "--jobs", "1")
    _run(pooled, "ray", "--ray", "--jobs", "2")
    delivered = digests(pooled / "pool")
    assert len(delivered) > len(CATEGORIES) * SHOTS * PER_SHAPE
    assert digests(pooled / "inline") == delivered
    assert digests(pooled / "ray") == delivered


def test_a_killed_run_resumes_to_what_an_uninterrupted_run_delivers(pooled: Path):
    env = {**os.environ, "ARTIAUG_CACHE": str(pooled / "cache")}
    run = subprocess.Popen(_command(pooled, "killed", "--jobs", "2"), env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 600
    while run.poll() is None and time.time() < deadline and not list((pooled / "killed").glob("*/*-00[0-9]")):
        time.sleep(0.05)
    if run.poll() is not None:
        pytest.skip("the run finished before it could be killed")
    os.killpg(run.pid, signal.SIGKILL)  # the run and its workers, mid-write as may be
    run.wait(timeout=60)
    assert not (pooled / "killed" / "index.jsonl").exists()
    _run(pooled, "killed", "--jobs", "2")
    assert digests(pooled / "killed") == digests(pooled / "pool")
    assert not list((pooled / "killed").rglob("*.tmp")) and not list((pooled / "killed").rglob(".staging"))
    _run(pooled, "killed", "--jobs", "2")  # once more: every attempt is on disk, none is made again
    report = json.loads((pooled / "killed" / "report.json").read_text())
    assert all(c["finished"] and c["accepted"] == SHOTS * PER_SHAPE for c in report["categories"])
    assert not report["workers"]
    assert digests(pooled / "killed") == digests(pooled / "pool")


def test_dataset_options_that_cannot_work_are_one_line(tmp_path: Path):
    result = runner.invoke(app, ["dataset", "--categories", "Scissors", "--ray-address", "auto"])
    assert result.exit_code == 2 and "--ray-address auto without --ray" in result.output, result.output
    (tmp_path / "a-file").write_text("x")
    result = runner.invoke(app, ["dataset", "--categories", "Scissors", "--settings", str(tmp_path / "a-file")])
    assert result.exit_code == 2 and "not a folder" in result.output, result.output
    result = runner.invoke(app, ["dataset", "--categories", " , "])
    assert result.exit_code == 2 and "no categories" in result.output, result.output
