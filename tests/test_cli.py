import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from artiaug.cli import app
from tests.conftest import HINGE_URDF, write_hinge

runner = CliRunner()


def test_demo_ingest_convert_validate(tmp_path: Path):
    result = runner.invoke(app, ["demo-data", str(tmp_path / "demo"), "--category", "Scissors", "--count", "2"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["ingest", str(tmp_path / "demo"), "--category", "Scissors",
                                 "--work", str(tmp_path / "work")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "work" / "ingest.json").read_text())
    assert len(summary["objects"]) == 2 and summary["groups"][0]["signature"] == "(revolute())"
    result = runner.invoke(app, ["decompose", "--work", str(tmp_path / "work"), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    pieces = json.loads((tmp_path / "work" / "decompose.json").read_text())
    assert len(pieces["links"]) == 4 and all(link["pieces"] >= 1 for link in pieces["links"])
    assert len(pieces["transfers"]) == 2 and "part names agree" in result.output
    again = runner.invoke(app, ["decompose", "--work", str(tmp_path / "work")])
    assert again.exit_code == 0 and "2/2" in again.output, again.output  # every link from the cache
    result = runner.invoke(app, ["train", "--work", str(tmp_path / "work"), "--epochs", "1", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "work" / "train.json").read_text())
    assert record["pairs"] == sum(t["pieces"] for t in pieces["transfers"]) and len(record["epoch_chamfer"]) == 1
    assert (tmp_path / "work" / "bases.pt").is_file()
    result = runner.invoke(app, ["convert", str(tmp_path / "demo" / "scissors_000"), str(tmp_path / "conv")])
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "conv" / "meta.json").read_text())
    assert meta["artiaug"]["collision"] == "pieces"
    report = tmp_path / "report.json"
    result = runner.invoke(app, ["validate", str(tmp_path / "conv"), str(tmp_path / "demo" / "scissors_001"),
                                 "--report", str(report)])
    assert result.exit_code == 0, result.output
    data = json.loads(report.read_text())
    assert data["passed"] == data["total"] == 2
    assert {c["name"] for c in data["assets"][0]["checks"]} >= {"load_mujoco", "sweep", "dynamics"}


def test_decompose_takes_the_settings_file_and_flags_over_it(tmp_path: Path):
    demo, work = str(tmp_path / "demo"), str(tmp_path / "work")
    assert runner.invoke(app, ["demo-data", demo, "--category", "Scissors", "--count", "2"]).exit_code == 0
    assert runner.invoke(app, ["ingest", demo, "--category", "Scissors", "--work", work]).exit_code == 0
    settings = tmp_path / "coarse.toml"
    settings.write_text("[decompose]\nmax_convex_hull = 1\nthreshold = 0.2\n")
    result = runner.invoke(app, ["decompose", "--work", work, "--settings", str(settings), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "work" / "decompose.json").read_text())
    assert record["config"]["max_convex_hull"] == 1 and record["config"]["threshold"] == 0.2
    assert all(link["pieces"] == 1 for link in record["links"])
    result = runner.invoke(app, ["decompose", "--work", work, "--settings", str(settings), "--threshold", "0.1"])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "work" / "decompose.json").read_text())
    assert record["config"]["max_convex_hull"] == 1 and record["config"]["threshold"] == 0.1


def test_convert_and_train_take_the_settings_file_and_flags_over_it(tmp_path: Path):
    demo, work = tmp_path / "demo", str(tmp_path / "work")
    assert runner.invoke(app, ["demo-data", str(demo), "--category", "Scissors", "--count", "2"]).exit_code == 0
    settings = tmp_path / "coarse.toml"
    settings.write_text("[decompose]\nmax_convex_hull = 1\nthreshold = 0.2\n[train]\nepochs = 2\nmax_pairs = 3\n")
    out = tmp_path / "conv"
    result = runner.invoke(app, ["convert", str(demo / "scissors_000"), str(out), "--settings", str(settings),
                                 "--no-refine"])
    assert result.exit_code == 0, result.output
    config = json.loads((out / "meta.json").read_text())["artiaug"]["decompose"]
    assert config["max_convex_hull"] == 1 and config["threshold"] == 0.2
    assert len(list((out / "textured_objs").glob("*-collision-*.obj"))) == 2  # one piece on each link
    result = runner.invoke(app, ["convert", str(demo / "scissors_000"), str(out), "--settings", str(settings),
                                 "--threshold", "0.1", "--force", "--no-refine"])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "meta.json").read_text())["artiaug"]["decompose"]["threshold"] == 0.1
    assert runner.invoke(app, ["ingest", str(demo), "--category", "Scissors", "--work", work]).exit_code == 0
    assert runner.invoke(app, ["decompose", "--work", work, "--jobs", "1"]).exit_code == 0
    result = runner.invoke(app, ["train", "--work", work, "--settings", str(settings), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "work" / "train.json").read_text())
    assert len(record["epoch_chamfer"]) == 2 and record["pairs"] == 3


def test_decompose_without_ingest_names_the_stage(tmp_path: Path):
    result = runner.invoke(app, ["decompose", "--work", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "artiaug ingest" in " ".join(result.output.split())


def test_failing_validation_exits_1(tmp_path: Path):
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["validate", str(tmp_path / "empty")])
    assert result.exit_code == 1


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path):
    folder = write_hinge(tmp_path / "obj", HINGE_URDF.replace('lower="-1.5" upper="0"', 'lower="1" upper="0"'))
    result = runner.invoke(app, ["convert", str(folder), str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "error:" in result.output and "Traceback" not in result.output
    assert "joint 'hinge' <limit>" in " ".join(result.output.split())
    assert not (tmp_path / "out").exists()


def test_a_device_that_cannot_be_used_is_one_line_before_any_stage_runs(tmp_path: Path):
    import torch

    from artiaug.deform.network import select_device
    from artiaug.errors import SettingsError

    for args in (["augment", "--category", "Scissors", "--device", "tpu"], ["train", "--device", "cuda:x"],
                 ["pretrain", "--out", str(tmp_path / "b.pt"), "--device", "gpu"]):
        result = runner.invoke(app, [*args, *(["--out", str(tmp_path / "out")] if args[0] == "augment" else [])])
        assert result.exit_code == 2 and "--device" in result.output and "Traceback" not in result.output, args
        assert len([line for line in result.output.splitlines() if line.strip()]) == 1, result.output
    assert not (tmp_path / "out").exists() and not (tmp_path / "b.pt").exists()
    if not torch.cuda.is_available():
        with pytest.raises(SettingsError, match="no CUDA device"):
            select_device("cuda")


def test_augment_bad_input_is_one_line_and_writes_nothing(tmp_path: Path):
    (tmp_path / "empty").mkdir()
    for args in (["augment", str(tmp_path / "empty"), "--category", "Scissors"],
                 ["augment", "--category", "Laptop"]):  # no demo objects of that category
        result = runner.invoke(app, [*args, "--out", str(tmp_path / "out"), "--work", str(tmp_path / "work")])
        assert result.exit_code == 2, result.output
        assert "error:" in result.output and "Traceback" not in result.output
        assert not (tmp_path / "out").exists()
    one = tmp_path / "one"
    runner.invoke(app, ["demo-data", str(one), "--category", "Scissors", "--count", "1"])
    result = runner.invoke(app, ["augment", str(one), "--category", "Scissors", "--out", str(tmp_path / "out"),
                                 "--work", str(tmp_path / "work")])
    assert result.exit_code == 2 and "at least two objects" in " ".join(result.output.split())
