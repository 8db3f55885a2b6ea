"""The evaluate stage end to end on demo objects: every method scored on the same split."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from artiaug.cli import app
from artiaug.validate import ValidateConfig

runner = CliRunner()


def test_evaluate_scores_every_method_against_the_held_out_objects(tmp_path: Path):
    assert runner.invoke(app, ["demo-data", str(tmp_path / "data"), "--category", "Scissors",
                               "--count", "5"]).exit_code == 0
    settings = tmp_path / "tiny.toml"
    settings.write_text("[augment]\nshots = 3\nper_shape = 2\n[train]\nepochs = 1\nmax_pairs = 16\n")
    result = runner.invoke(app, ["evaluate", str(tmp_path / "data"), "--category", "Scissors", "--settings",
                                 str(settings), "--out", str(tmp_path / "eval"), "--work", str(tmp_path / "work"),
                                 "--seeds", "0", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    summary = report["summary"]
    assert len(summary["shots"]) == 3 and len(summary["test"]) == 2
    assert set(report["means"]) == {"shots", "scaling", "independent", "uncorrected", "ours"}
    for r in summary["results"]:
        s = r["scores"]
        assert s["mmd"] >= 0 and 0 <= s["cov"] <= 1 and 0 <= s["nna"] <= 1 and 0 <= s["jsd"] <= 1
        assert 0 <= s["cov_balanced"] <= 1 and s["cov_sd"] >= 0 and s["nna_sd"] >= 0 and s["draws"] >= 1
        if r["method"] == "shots":
            assert r["attempted"] == 3
        elif r["method"] == "uncorrected":  # 2 codes per shot, as drawn, every one scored
            assert r["attempted"] == 6 and r["valid"] == r["first_try"] <= 6
        else:  # 2 accepted per shot asked for; rejected attempts drawn again, up to 4 x 2 per shot
            assert r["valid"] == 6 and 6 <= r["attempted"] <= 24 and 0 <= r["first_try"] <= r["valid"]
            assert 0 <= r["apd"] < ValidateConfig().tolerance  # accepted: no state beyond the tolerance
    assert report["means"]["shots"]["validity"] is None
    ours = next(r for r in summary["results"] if r["method"] == "ours")
    assert report["means"]["ours"]["validity"] == pytest.approx(ours["valid"] / ours["attempted"])
    table = (tmp_path / "eval" / "Scissors.md").read_text()
    assert "first try %" in table and "APD" in table
    assert all(f"| {m} |" in table for m in ("shots", "scaling", "independent", "uncorrected", "ours"))
    # a method's scores are its own: the same whichever other methods run beside it
    alone = runner.invoke(app, ["evaluate", str(tmp_path / "data"), "--category", "Scissors", "--settings",
                                str(settings), "--out", str(tmp_path / "alone"), "--work", str(tmp_path / "work"),
                                "--seeds", "0", "--device", "cpu", "--methods", "scaling"])
    assert alone.exit_code == 0, alone.output
    again = json.loads((tmp_path / "alone" / "evaluation.json").read_text())["summary"]["results"]
    assert [r["scores"] for r in again] == [r["scores"] for r in summary["results"] if r["method"] == "scaling"]
    # scored again from what the run left, nothing made anew: the same scores
    rescored = runner.invoke(app, ["evaluate", str(tmp_path / "data"), "--category", "Scissors", "--settings",
                                   str(settings), "--out", str(tmp_path / "alone"), "--work", str(tmp_path / "none"),
                                   "--seeds", "0", "--device", "cpu", "--methods", "scaling", "--score-only"])
    assert rescored.exit_code == 0, rescored.output
    assert json.loads((tmp_path / "alone" / "evaluation.json").read_text())["summary"]["results"] == again
    assert not (tmp_path / "none" / "bases.pt").exists()
    missing = runner.invoke(app, ["evaluate", str(tmp_path / "data"), "--category", "Scissors", "--settings",
                                  str(settings), "--out", str(tmp_path / "alone"), "--work", str(tmp_path / "work"),
                                  "--seeds", "1", "--methods", "scaling", "--score-only"])
    assert missing.exit_code == 2 and "without --score-only" in missing.output
