"""End to end on procedural demo data: every stage, resumption, and the guarantees of the output folder."""

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from artiaug.cli import app
from artiaug.io.dataset import load_object
from artiaug.io.workfolder import REJECTED_DIR
from artiaug.settings import load_settings
from artiaug.stages.sample import sample
from artiaug.validate import validate_asset

runner = CliRunner()

TINY = """
[augment]
shots = 3
per_shape = 2
sheet = 2
animations = 1
mjcf = true

[train]
epochs = 1
max_pairs = 16
"""


def _augment_tiny(root: Path) -> str:
    """``augment`` on the demo Scissors with :data:`TINY` settings, into ``root/out`` and ``root/work``;
    its output."""
    settings = root / "tiny.toml"
    settings.write_text(TINY)
    args = ["augment", "--category", "Scissors", "--out", str(root / "out"), "--work", str(root / "work"),
            "--settings", str(settings), "--device", "cpu", "--format", "urdf,mjcf"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def augmented(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, str]:
    root = tmp_path_factory.mktemp("augment")
    output = _augment_tiny(root)
    return root, root / "out", root / "work", output


def test_the_report_reads_back_typed_as_written_and_an_outdated_one_names_the_command(augmented, tmp_path: Path):
    """``report.json`` reads into its typed record (every attempt a :class:`SampleRecord`, augment's
    summary with it) and writes back the same file; one written with other fields is one error naming
    the command that writes it."""
    from artiaug.errors import ArtiaugError
    from artiaug.stages.sample import SampleRecord, read_report, write_report

    _, out, _, _ = augmented
    report = read_report(out)
    raw = json.loads((out / "report.json").read_text())
    assert all(isinstance(r, SampleRecord) for r in report.samples) and len(report.samples) == len(raw["samples"])
    assert report.summary == raw["summary"] and report.fingerprint == raw["fingerprint"] and report.settings is None
    write_report(tmp_path, report)
    assert (tmp_path / "report.json").read_text() == (out / "report.json").read_text()
    (tmp_path / "report.json").write_text(json.dumps({"samples": raw["samples"]}))  # no fingerprint
    with pytest.raises(ArtiaugError, match="artiaug sample"):
        read_report(tmp_path)


def test_augment_writes_validated_textured_samples(augmented):
    _, out, _, output = augmented
    report = json.loads((out / "report.json").read_text())
    summary = report["summary"]
    # 2 accepted per shot were asked for: rejected attempts are drawn again, up to 4 x 2 per shot
    assert summary["passed"] == 6 and summary["attempted"] == summary["passed"] + summary["rejected"] <= 24
    assert summary["passed"] == summary["first_try"] + summary["corrected"] + summary["trimmed"]
    for shot in summary["shots"]:
        mine = [s for s in report["samples"] if s["reference"] == shot]
        assert sum(s["passed"] for s in mine) == 2 and [s["attempt"] for s in mine] == list(range(len(mine)))
    assert set(summary["stage_seconds"]) >= {"ingest", "decompose", "train", "sync", "sample"}
    passed = [s for s in report["samples"] if s["passed"]]
    assert passed, "no demo sample passed validation"
    for s in report["samples"]:
        folder = Path(s["path"])
        assert folder.is_dir() and (folder.parent.name == "rejected") != s["passed"]
    for s in passed:
        folder = Path(s["path"])
        assert validate_asset(folder).passed
        assert list((folder / "images").glob("*.png"))
        assert any("map_Kd" in p.read_text() for p in (folder / "textured_objs").glob("*.mtl"))
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["artiaug"]["reference"] == s["reference"] and meta["model_cat"] == "Scissors"
    resolved = json.loads((out / "settings.json").read_text())
    assert resolved["shots"] == summary["shots"] and len(resolved["shots"]) == 3
    assert resolved["settings"]["per_shape"] == 2 and resolved["settings"]["source"].endswith("tiny.toml")
    sheets = sorted(p.name for p in (out / "contact_sheets").glob("*.png"))
    assert sheets == sorted(f"{s}.png" for s in resolved["shots"])
    assert "6 samples accepted of" in " ".join(output.split())


def test_augment_writes_mjcf_animations_and_a_dataset_card_whose_code_runs(augmented):
    _, out, _, _ = augmented
    report = json.loads((out / "report.json").read_text())
    passed = [Path(s["path"]) for s in report["samples"] if s["passed"]]
    for folder in passed:
        model = mujoco.MjModel.from_xml_path(str(folder / "model.xml"))
        assert model.njnt == len(load_object(folder).movable_joints()) and model.ntex >= 1
        assert (model.dof_damping > 0).all() and "<dynamics damping=" in (folder / "mobility.urdf").read_text()
    shots = report["summary"]["shots"]
    firsts = [next(p.name for p in passed if json.loads((p / "meta.json").read_text())["artiaug"]["reference"] == s)
              for s in shots]
    assert sorted(p.name for p in (out / "animations").glob("*.gif")) == sorted(f"{n}.gif" for n in shots + firsts)
    card = (out / "README.md").read_text()
    assert "6 of" in card and all(f"](contact_sheets/{s}.png)" in card for s in shots)
    assert all(f"](animations/{n}.gif)" in card for n in shots + firsts) and "demo objects" in card
    blocks = re.findall(r"### (\w+)\n\n```python\n(.*?)```", card, re.S)
    assert [name for name, _ in blocks] == ["MuJoCo", "PyBullet", "SAPIEN", "Genesis"]
    ran = []
    for name, code in blocks:
        module = {"MuJoCo": "mujoco", "PyBullet": "pybullet", "SAPIEN": "sapien", "Genesis": "genesis"}[name]
        if name in ("SAPIEN", "Genesis") and importlib.util.find_spec(module) is None:
            continue  # optional simulators: their code runs where they are installed
        done = subprocess.run([sys.executable, "-c", code], cwd=out, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, (name, done.stderr[-2000:])
        assert "joints" in done.stdout
        ran.append(name)
    assert {"MuJoCo", "PyBullet"} <= set(ran)


def test_a_sample_that_passes_while_grazing_is_polished_and_never_traded_for_a_failing_one(augmented):
    """A first-try pass whose deepest new contact is beyond the correction's margin is corrected too;
    the corrected version is kept only if it passes."""
    root, out, _, _ = augmented
    settings = load_settings("Scissors", root / "tiny.toml")
    margin = settings.correct.margin * settings.validate.tolerance
    for s in json.loads((out / "report.json").read_text())["samples"]:
        if s["correction"].get("polish"):
            assert s["first_try"] and s["passed"], s["name"]
        elif s["first_try"]:
            worst = validate_asset(Path(s["path"]), settings.validate).worst
            assert worst is None or worst.fraction <= margin, (s["name"], worst)


def test_samples_are_new_shapes_with_the_reference_topology(augmented):
    _, out, work, _ = augmented
    report = json.loads((out / "report.json").read_text())
    ingest = json.loads((work / "ingest.json").read_text())
    folders = {o["object_id"]: Path(o["folder"]) for o in ingest["objects"]}
    for s in report["samples"]:
        sample, reference = load_object(Path(s["path"])), load_object(folders[s["reference"]])
        a, b = sample.all_vertices(), reference.all_vertices()
        assert a.shape == b.shape  # topology kept: same vertices, faces and UVs
        assert np.abs(a - b).max() > 1e-4 * reference.bbox_diagonal()  # but not the same shape
        assert [j.type for j in sample.joints] == [j.type for j in reference.joints]


def test_synchronization_reproduces_every_shot(augmented):
    _, _, work, _ = augmented
    sync = json.loads((work / "sync.json").read_text())
    assert len(sync["references"]) == 3
    for r in sync["references"]:
        assert r["converged"] and r["code_dim"] == 3 and r["residual_max"] < 1e-6


def test_a_second_run_resumes_and_other_settings_are_refused(augmented):
    root, out, work, _ = augmented
    before = json.loads((out / "report.json").read_text())["samples"]
    args = ["augment", "--category", "Scissors", "--out", str(out), "--work", str(work),
            "--settings", str(root / "tiny.toml"), "--device", "cpu"]
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert json.loads((out / "report.json").read_text())["samples"] == before
    other = runner.invoke(app, [*args, "--per-shape", "3"])
    assert other.exit_code == 2 and "other settings" in " ".join(other.output.split())


def _sample_folders(target: Path) -> set[str]:
    rejected = target / REJECTED_DIR
    return ({p.name for p in target.iterdir() if p.is_dir() and p.name != REJECTED_DIR}
            | ({p.name for p in rejected.iterdir()} if rejected.is_dir() else set()))


def test_sampling_again_leaves_no_earlier_sample(augmented, tmp_path: Path):
    root, out, work, _ = augmented
    shots = {r["reference"] for r in json.loads((out / "report.json").read_text())["samples"]}
    ingested = json.loads((work / "ingest.json").read_text())
    references = {r["object_id"]: Path(r["folder"]) for r in ingested["objects"] if r["object_id"] in shots}
    settings = load_settings("Scissors", root / "tiny.toml")
    target = tmp_path / "samples"
    first = sample(work, references, target, settings)
    assert _sample_folders(target) == {r.name for r in first} and sum(r.passed for r in first) == 2 * len(references)
    (target / "notes").mkdir()  # not a sample: left alone

    fewer = sample(work, references, target, replace(settings, per_shape=1, seed=1))  # other settings
    assert _sample_folders(target) == {r.name for r in fewer} | {"notes"}

    redo = fewer[0]  # a sample redone (its folder gone) replaces an earlier outcome in the other place
    shutil.rmtree(redo.path)
    planted = target / REJECTED_DIR / redo.name if redo.passed else target / redo.name
    planted.mkdir(parents=True)
    again = sample(work, references, target, replace(settings, per_shape=1, seed=1))
    assert not planted.exists() and Path(again[0].path).is_dir()
    assert _sample_folders(target) == {r.name for r in fewer} | {"notes"}


def test_a_reference_that_cannot_be_sampled_is_skipped_and_the_others_carry_on(augmented, tmp_path: Path,
                                                                               monkeypatch):
    import artiaug.stages.sample as stage
    from artiaug.errors import ArtiaugError

    root, out, work, _ = augmented
    shots = sorted({r["reference"] for r in json.loads((out / "report.json").read_text())["samples"]})
    ingested = json.loads((work / "ingest.json").read_text())
    references = {r["object_id"]: Path(r["folder"]) for r in ingested["objects"] if r["object_id"] in shots}
    settings = load_settings("Scissors", root / "tiny.toml")
    real = stage.reference_state

    def broken(work_folder, ref_id, *args):
        if ref_id == shots[0]:
            raise ArtiaugError("pieces cannot be read", path=work_folder / "pieces",
                               fix="run 'artiaug decompose' again")
        return real(work_folder, ref_id, *args)

    monkeypatch.setattr(stage, "reference_state", broken)
    target = tmp_path / "samples"
    records = sample(work, references, target, settings)
    assert {r.reference for r in records} == set(shots[1:])
    assert sum(r.passed for r in records) == 2 * (len(shots) - 1)
    report = json.loads((target / "report.json").read_text())
    assert list(report["skipped"]) == [shots[0]] and "run 'artiaug decompose' again" in report["skipped"][shots[0]]
    assert not [p for p in target.rglob(f"{shots[0]}-*") if p.is_dir()]
    monkeypatch.setattr(stage, "reference_state", lambda *args: broken(work, shots[0]))
    with pytest.raises(ArtiaugError, match="no reference could be sampled"):
        sample(work, references, tmp_path / "none", settings)


def test_correct_repairs_what_sampling_without_correction_rejected(augmented, tmp_path: Path):
    _, _, work, _ = augmented
    target = tmp_path / "uncorrected"
    bent = tmp_path / "bent.toml"  # kept flat, the demo scissors' legs pass as drawn; bent, some collide
    bent.write_text(TINY.replace("[augment]\n", "[augment]\nplate = false\n"))
    common = ["--work", str(work), "--settings", str(bent)]
    result = runner.invoke(app, ["sample", *common, "--out", str(target), "--no-correct"])
    assert result.exit_code == 0, result.output
    before = json.loads((target / "report.json").read_text())["samples"]
    assert not any(s["corrected"] for s in before)
    assert any(not s["passed"] for s in before), "the demo scissors must have a sample to correct"
    result = runner.invoke(app, ["correct", str(target), *common])
    assert result.exit_code == 0, result.output
    after = json.loads((target / "report.json").read_text())["samples"]
    assert [s["name"] for s in after] == [s["name"] for s in before]
    for old, new in zip(before, after, strict=True):
        if old["passed"]:
            assert new == old  # what passed is left as it was
        else:
            assert new["corrected"] or new["failed"] != ["sweep"]  # every rejection by contact was corrected
            assert Path(new["path"]).is_dir() and (Path(new["path"]).parent.name == "rejected") != new["passed"]
    assert sum(s["passed"] for s in after) >= sum(s["passed"] for s in before)


def test_a_piece_one_object_models_inside_another_part_runs_through_every_stage(tmp_path: Path, monkeypatch):
    """One object carries a piece buried inside its fixed blade (a screw modelled inside the blade): no
    outer surface sample lies on it, and the other objects have nothing of its kind. Decompose still
    gives it a counterpart in every other object, and every later stage runs; fine-tuning leaves the
    screw out, and in every sample it is carried by the field of the blade around it: it stays inside
    the blade however the blade was deformed, as it does in the reference."""
    from artiaug.decompose.correspond import own_piece
    from artiaug.io.pieces import read_correspondence
    from artiaug.simready import convex_hull
    from artiaug.stages import decompose

    original = decompose._object_pieces
    buried: dict[str, int] = {}

    def with_a_screw(asset, found, config):
        item = original(asset, found, config)
        if asset.object_id == "scissors_000":  # inside the biggest piece (a blade slab), away from its faces
            host = max(range(len(item.pieces)), key=lambda m: np.ptp(item.pieces[m].vertices, axis=0).prod())
            vertices = item.pieces[host].vertices
            centre, extent = vertices.mean(axis=0), np.ptp(vertices, axis=0)
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.02 * extent
            screw = convex_hull(centre + corners, 1e-6)
            on_link = item.sample_link == item.piece_link[host]
            hulls = [h for h, k in zip(item.pieces, item.piece_link, strict=True) if k == item.piece_link[host]]
            assert (own_piece(item.samples[on_link], [*hulls, screw]) != len(hulls)).all()  # no sample on it
            item.pieces.append(screw)
            item.piece_link = np.append(item.piece_link, item.piece_link[host])
            buried[asset.object_id] = len(item.pieces) - 1
            buried["host"] = host
        return item

    monkeypatch.setattr(decompose, "_object_pieces", with_a_screw)
    _augment_tiny(tmp_path)
    assert buried, "the screw was never added"
    decomposed = json.loads((tmp_path / "work" / "decompose.json").read_text())
    pairs = [t for t in decomposed["transfers"] if t["reference"] == "scissors_000"]
    assert pairs
    for t in pairs:
        corr = read_correspondence(tmp_path / "work", t["reference"], t["other"])
        screw = list(corr.pieces).index(buried["scissors_000"])
        assert screw in t["empty"] and screw in t["flagged"]  # no surface to match, so nothing matched it
        assert all(len(i) >= 16 for i in corr.indices)  # yet no counterpart is empty
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any(s["passed"] for s in report["samples"] if s["reference"] == "scissors_000")

    from artiaug.compose import blend_weights, compose
    from artiaug.decompose.convex import plane_equations, signed_distance_bound
    from artiaug.deform.mvc import mean_value_coordinates
    from artiaug.stages.sample import reference_state
    from artiaug.stages.train import category_pairs

    screw, host = buried["scissors_000"], buried["host"]
    synced = json.loads((tmp_path / "work" / "sync.json").read_text())["references"]
    record = next(r for r in synced if r["reference"] == "scissors_000")
    assert screw in record["carried"] and record["absent"] >= len(pairs)
    learned = category_pairs(tmp_path / "work")
    assert learned and not [q for q in learned if q.reference == "scissors_000" and q.piece == screw]  # nor trained
    settings = load_settings("Scissors", tmp_path / "tiny.toml")
    state, bent = (reference_state(tmp_path / "work", "scissors_000", tmp_path / "work" / "demo-data" / "scissors_000",
                                   "synchronized", replace(settings, plate=plate)) for plate in (True, False))
    rng = np.random.default_rng(0)
    inside = signed_distance_bound(state.lay.pieces[screw].vertices, plane_equations(state.lay.pieces[host]))
    assert inside.max() < 0  # at rest
    reference = state.gen.reference
    part = state.lay.parts[state.lay.part_of(state.lay.piece_link[screw])]
    rows = part.piece_rows[screw]
    others = [m for m in sorted(part.piece_rows) if m != screw]  # the blade's pieces around the screw
    span = float(np.linalg.norm(np.ptp(part.points, axis=0)))
    weights = blend_weights(part.points[rows], [state.lay.pieces[m] for m in others], settings.blend * span)
    assert weights[:, others.index(host)].min() > 0.2  # the piece it sits in leads, with those it overlaps
    coordinates = [mean_value_coordinates(part.points[rows], reference.cages_metres()[m], reference.faces)
                   for m in others]
    for _ in range(4):
        drawn = state.gen.draw(rng)
        moved = compose(state.lay, drawn.displacements, state.thickness)[1]
        assert signed_distance_bound(moved[screw].vertices, plane_equations(moved[host])).max() < 0
        coefficients = np.einsum("mkd,d->mk", reference.maps, drawn.params)
        offsets = reference.offsets(coefficients)
        blade = sum(w[:, None] * (phi @ offsets[m])  # the blade's field where the screw sits
                    for w, phi, m in zip(weights.T, coordinates, others, strict=True))
        assert np.abs(blade).max() > 1e-4  # it moves where the screw sits, and the screw with it
        own = bent.gen.displace(drawn.params)  # the leg's field before it is kept flat
        np.testing.assert_allclose(own[state.lay.parts.index(part)][rows], blade, atol=1e-9)


def test_a_link_cluttered_with_small_parts_in_one_object_only_runs_through_every_stage(tmp_path: Path):
    """One object's fixed blade carries 24 small studs (buttons, rivets) that no other object has, each
    welded onto the face away from the other blade. Its link stays within ``max_pieces`` pieces, every
    piece of every pair has a counterpart, and the object is sampled like the others, studs included."""
    import trimesh

    from artiaug.decompose.convex import DecomposeConfig

    data = tmp_path / "data"
    assert runner.invoke(app, ["demo-data", str(data), "--category", "Scissors"]).exit_code == 0
    folder = data / "scissors_000"
    asset = load_object(folder)
    blade = trimesh.util.concatenate([trimesh.Trimesh(v.mesh.vertices, v.mesh.faces)
                                      for v in asset.links["link_body"].visuals if v.name == "blade"])
    other = np.concatenate([v.mesh.vertices for v in asset.links["link_0"].visuals])
    away = -1.0 if other[:, 2].mean() > blade.vertices[:, 2].mean() else 1.0
    face = blade.vertices[:, 2].max() if away > 0 else blade.vertices[:, 2].min()
    outer = blade.submesh([np.flatnonzero(blade.face_normals[:, 2] * away > 0.99)], append=True)
    points, _ = trimesh.sample.sample_surface(outer, 24, seed=0)
    size = 0.02 * float(np.ptp(blade.vertices[:, 0]))
    studs = []
    for x, y, _ in points:
        z_lo, z_hi = sorted([face - away * 0.5 * size, face + away * size])  # sunk half into the blade
        studs.append(trimesh.creation.box(bounds=[[x - size, y - size, z_lo], [x + size, y + size, z_hi]]))
    trimesh.util.concatenate(studs).export(folder / "textured_objs" / "studs.obj")
    urdf = (folder / "mobility.urdf").read_text()
    visual = ('<visual name="stud"><origin xyz="0 0 0" rpy="0 0 0"/><geometry>'
              '<mesh filename="textured_objs/studs.obj"/></geometry></visual>')
    (folder / "mobility.urdf").write_text(urdf.replace('<visual name="blade">', visual + '<visual name="blade">', 1))

    settings = tmp_path / "tiny.toml"
    settings.write_text(TINY)
    result = runner.invoke(app, ["augment", str(data), "--category", "Scissors", "--out", str(tmp_path / "out"),
                                 "--work", str(tmp_path / "work"), "--settings", str(settings), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    from artiaug.io.pieces import read_correspondence

    decomposed = json.loads((tmp_path / "work" / "decompose.json").read_text())
    cluttered = [lk for lk in decomposed["links"] if lk["object_id"] == "scissors_000" and lk["link"] == "link_body"]
    assert cluttered and cluttered[0]["pieces"] <= DecomposeConfig().max_convex_hull
    for t in decomposed["transfers"]:
        corr = read_correspondence(tmp_path / "work", t["reference"], t["other"])
        assert all(len(i) >= DecomposeConfig().min_points for i in corr.indices)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert "scissors_000" in report["summary"]["shots"]
    mine = [s for s in report["samples"] if s["reference"] == "scissors_000" and s["passed"]]
    assert len(mine) == 2
    for s in mine:
        sample = load_object(Path(s["path"]))
        assert sum(v.name == "stud" for v in sample.links["link_body"].visuals) == 1
