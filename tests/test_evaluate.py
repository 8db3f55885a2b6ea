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


_OPENED: list[tuple[str, str]] = []
_PHASE: list[str] = []


def _record_opens(event: str, args: tuple) -> None:
    """An audit hook (it cannot be removed): while a phase is set, every file opened, with the phase."""
    if _PHASE and event == "open" and isinstance(args[0], (str, Path)):
        _OPENED.append((_PHASE[-1], str(Path(args[0]).resolve())))


def test_evaluate_and_tune_read_a_test_object_only_to_ingest_it_and_to_score_against_it(tmp_path: Path,
                                                                                       monkeypatch):
    """Decomposition, fine-tuning, synchronization, sampling and tuning see the shots alone: every file
    opened under a held-out object's folder is opened while ingesting (to split the category) or while
    evaluate scores against it; and no work-folder artefact but ingest.json names a held-out object."""
    import sys

    from artiaug.stages import evaluate as evaluate_stage
    from artiaug.stages import tune as tune_stage

    assert runner.invoke(app, ["demo-data", str(tmp_path / "data"), "--category", "Scissors",
                               "--count", "5"]).exit_code == 0
    settings = tmp_path / "tiny.toml"
    settings.write_text("[augment]\nshots = 3\nper_shape = 1\n[train]\nepochs = 1\nmax_pairs = 16\n")

    def phase(name: str, fn):
        def run(*args, **kwargs):
            _PHASE.append(name)
            try:
                return fn(*args, **kwargs)
            finally:
                _PHASE.pop()
        return run

    for stage, name, label in ((evaluate_stage, "ingest", "ingest"), (evaluate_stage, "fit_shots", "train"),
                               (evaluate_stage, "sync", "sync"), (evaluate_stage, "sample", "sample"),
                               (evaluate_stage, "clouds", "score"), (tune_stage, "ingest", "ingest"),
                               (tune_stage, "fit_shots", "tune"), (tune_stage, "sync", "tune"),
                               (tune_stage, "draw_clouds", "tune")):
        monkeypatch.setattr(stage, name, phase(label, getattr(stage, name)))
    sys.addaudithook(_record_opens)
    _OPENED.clear()
    _PHASE.append("command")
    common = ["--category", "Scissors", "--settings", str(settings), "--work", str(tmp_path / "work"),
              "--device", "cpu"]
    try:
        evaluated = runner.invoke(app, ["evaluate", str(tmp_path / "data"), *common, "--out", str(tmp_path / "eval"),
                                        "--seeds", "0", "--methods", "shots,scaling,ours"])
        tuned = runner.invoke(app, ["tune", str(tmp_path / "data"), *common, "--out", str(tmp_path / "tune"),
                                    "--grid", "sync.spread=1,3", "--draws", "2"])
    finally:
        _PHASE.clear()
    assert evaluated.exit_code == 0, evaluated.output
    assert tuned.exit_code == 0, tuned.output
    summary = json.loads((tmp_path / "eval" / "evaluation.json").read_text())["summary"]
    test = [str((tmp_path / "data" / t).resolve()) for t in summary["test"]]
    shots = [str((tmp_path / "data" / s).resolve()) for s in summary["shots"]]
    phases = {p for p, path in _OPENED if any(path.startswith(t + "/") for t in test)}
    assert phases == {"ingest", "score"}
    assert {"train", "sample", "tune"} <= {p for p, path in _OPENED if any(path.startswith(s + "/") for s in shots)}
    for artefact in (tmp_path / "work").rglob("*"):
        if artefact.is_file() and artefact.name != "ingest.json":
            text = artefact.read_bytes()
            assert not any(t.encode() in text or t.encode() in str(artefact).encode() for t in summary["test"]), \
                artefact
    # the tune: each held-out shot scored for each candidate, the least mean chosen, and said so
    record = json.loads((tmp_path / "tune" / "tune.json").read_text())
    assert record["shots"] == summary["shots"] and record["protocol"].startswith("leave-one-shot-out")
    assert [c["values"] for c in record["candidates"]] == [{"sync.spread": "1"}, {"sync.spread": "3"}]
    for c in record["candidates"]:
        assert set(c["folds"]) == set(summary["shots"]) and all(v > 0 for v in c["folds"].values())
        assert c["mean"] == pytest.approx(sum(c["folds"].values()) / 3)
    assert record["chosen"] == min(record["candidates"], key=lambda c: c["mean"])["values"]
    assert f"[sync]\nspread = {record['chosen']['sync.spread']}" in tuned.output
    assert sorted(p.name for p in (tmp_path / "work" / "tune").iterdir()) == sorted(
        f"without-{s}" for s in summary["shots"])


def test_tune_refuses_a_grid_it_cannot_read(tmp_path: Path):
    from artiaug.errors import ArtiaugError
    from artiaug.settings import load_settings
    from artiaug.stages.tune import candidates, parse_grid

    for bad, message in (("spread", "SETTING=VALUE"), ("sync.spread=", "SETTING=VALUE")):
        with pytest.raises(ArtiaugError, match=message):
            parse_grid([bad])
    with pytest.raises(ArtiaugError, match="given twice"):
        parse_grid(["blend=0.1", "blend=0.2"])
    settings = load_settings("Scissors")
    for bad, message in (("sync.spread=fast", "not a value"), ("sink.spread=1", "unknown table"),
                         ("sync.speed=1", "unknown setting"), ("unturn=1", "not a bool"),
                         ("category=1", "cannot be set")):
        with pytest.raises(ArtiaugError, match=message):
            candidates(settings, parse_grid([bad]))
    made = candidates(settings, parse_grid(["sync.spread=1,5", "blend=0.2"]))
    assert [v for v, _ in made] == [{"sync.spread": "1", "blend": "0.2"}, {"sync.spread": "5", "blend": "0.2"}]
    assert [(s.sync.spread, s.blend) for _, s in made] == [(1.0, 0.2), (5.0, 0.2)]
    assert isinstance(made[0][1].sync.spread, float)
