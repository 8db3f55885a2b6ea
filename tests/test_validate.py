"""Validation on tiny objects whose answer is known: a lid that swings into a post, and one that does not."""

import dataclasses
import importlib.util
import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from artiaug.asset import Joint, SurfaceMesh, Visual
from artiaug.demo import make_demo_asset
from artiaug.demo.texture import write_texture
from artiaug.errors import ValidationError
from artiaug.io.export import write_asset
from artiaug.simready import (
    MIN_VOLUME,
    SimReadyConfig,
    make_sim_ready,
    needs_back_sheet,
    swept_volume,
    with_back_sheet,
)
from artiaug.stages.convert import convert, validate
from artiaug.validate import ValidateConfig, validate_asset
from artiaug.validate.report import limit_mismatch
from artiaug.validate.run import load_mujoco
from tests.conftest import HINGE_URDF, write_hinge

POST = ('<visual name="post-3"><origin xyz="0.01 0.125 0.04"/><geometry>'
        '<mesh filename="textured_objs/box.obj" scale="0.02 0.08 0.02"/></geometry></visual>')


def _object(tmp_path: Path, with_post: bool) -> Path:
    urdf = HINGE_URDF
    if with_post:  # a post under the lid's sweep: the lid closes through it
        urdf = urdf.replace('<link name="body">\n', '<link name="body">\n    ' + POST + "\n")
    folder = write_hinge(tmp_path / ("post" if with_post else "free"), urdf)
    return convert(folder, tmp_path / f"{folder.name}-out")


def test_free_hinge_passes_every_check(tmp_path: Path):
    report = validate_asset(_object(tmp_path, with_post=False))
    assert report.passed, report.summary()
    assert {c.name for c in report.checks} == {"load_mujoco", "sweep", "rest", "dynamics", "load_pybullet"}
    assert report.diagonal > 0


def test_lid_through_post_fails_with_pair_joint_and_depth(tmp_path: Path):
    report = validate_asset(_object(tmp_path, with_post=True))
    assert not report.passed
    sweep = report.check("sweep")
    assert sweep is not None and not sweep.passed
    worst = report.failures[0]
    assert {worst.body_a, worst.body_b} == {"world", "lid"}
    assert worst.joint == "hinge" and worst.value < -0.3  # the lid opens into the post
    assert worst.fraction > 0.01
    assert "world|lid" in sweep.detail or "lid" in sweep.detail


def test_tolerance_is_a_fraction_of_the_diagonal(tmp_path: Path):
    folder = _object(tmp_path, with_post=True)
    strict = validate_asset(folder, ValidateConfig(tolerance=0.01, pybullet=False))
    loose = validate_asset(folder, ValidateConfig(tolerance=10.0, pybullet=False))
    assert not strict.check("sweep").passed and loose.check("sweep").passed
    assert loose.worst is not None and loose.worst.depth == pytest.approx(strict.worst.depth)


def test_folder_without_urdf_is_a_failed_report(tmp_path: Path):
    (tmp_path / "empty").mkdir()
    [report] = validate([tmp_path / "empty"])
    assert not report.passed and "mobility.urdf" in report.summary()


def test_continuous_joint_sweeps_a_full_turn(tmp_path: Path):
    urdf = HINGE_URDF.replace('type="revolute"', 'type="continuous"').replace(
        '<limit lower="-1.5" upper="0" effort="1" velocity="1"/>', "")
    folder = write_hinge(tmp_path / "cont", urdf)
    out = convert(folder, tmp_path / "cont-out")
    assert 'type="continuous"' in (out / "mobility.urdf").read_text()
    report = validate_asset(out, ValidateConfig(pybullet=True))
    # a full turn (0 .. 2 pi) also swings the lid down through the body, which [-1.5, 0] never did
    assert not report.passed
    assert report.failures[0].joint == "hinge" and report.failures[0].value > 0.1
    assert report.check("load_pybullet").passed
    # driven round, the lid jams on the body it would pass through
    assert not report.check("dynamics").passed and "hinge driven to turn" in report.check("dynamics").detail


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """m^3 enclosed by a triangle mesh, signed: nil for a double-sided surface."""
    tri = vertices[faces] - vertices.mean(axis=0)
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


def test_a_nearly_flat_visual_gets_a_back_sheet_and_loads(tmp_path: Path):
    """A deformed double-sided 2 mm key cap is no longer exactly planar and encloses nothing: MuJoCo refuses
    it bare ("mesh volume is too small")."""
    rng = np.random.default_rng(0)
    asset = make_demo_asset("Scissors", rng, write_texture(tmp_path / "t.png", rng))
    link = next(j.child for j in asset.joints if j.movable)
    centre = asset.links[link].visuals[0].mesh.vertices.mean(axis=0)
    cap = np.array([[0, 0, 0], [2e-3, 0, 0], [2e-3, 2e-3, 1e-9], [0, 2e-3, 0]]) + centre
    faces = np.array([[0, 1, 2], [0, 2, 3], [2, 1, 0], [3, 2, 0]])  # both sides
    assert abs(_signed_volume(cap, faces)) < 1e-15 and swept_volume(cap, faces) < 1e-15
    links = dict(asset.links)
    links[link] = dataclasses.replace(links[link], visuals=[*links[link].visuals,
                                                            Visual("key-1", SurfaceMesh(cap, faces))])
    sim = make_sim_ready(dataclasses.replace(asset, links=links), SimReadyConfig())
    sheet = sim.visuals[link][-1]
    # no face added: one side moves behind the other, onto copies of its vertices, winding kept
    moved = sheet.faces.min(axis=1) >= 4
    assert len(sheet.faces) == 4 and len(sheet.vertices) == 8 and moved.sum() == 2
    assert np.array_equal(sheet.faces[~moved], faces[~moved]) and np.array_equal(sheet.faces[moved] - 4, faces[moved])
    assert swept_volume(sheet.vertices, sheet.faces) >= MIN_VOLUME
    kept = cap[faces[~moved][0]]
    looks = np.cross(kept[1] - kept[0], kept[2] - kept[0])
    assert (sheet.vertices[sheet.faces[moved]].mean(axis=(0, 1)) - kept.mean(axis=0)) @ looks < 0  # behind it
    out = write_asset(sim, tmp_path / "capped")
    load_mujoco(out / "mobility.urdf")


def test_only_visuals_that_mujoco_would_refuse_get_a_back_sheet():
    """A one-sided flat panel gets a reversed copy behind it; a double-sided or open surface that is not
    flat encloses no signed volume but loads in MuJoCo as it is, and keeps its faces."""
    panel = SurfaceMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) * 0.1,
                        np.array([[0, 1, 2], [0, 2, 3]]))
    assert needs_back_sheet(panel, 1e-9)
    sheet = with_back_sheet(panel, 1e-4)
    assert len(sheet.faces) == 4 and np.allclose(sheet.vertices[4:, 2], -1e-4)  # behind the face (+z)
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    double = SurfaceMesh(np.asarray(box.vertices), np.concatenate([box.faces, box.faces[:, ::-1]]))
    assert abs(_signed_volume(double.vertices, double.faces)) < 1e-15 and not needs_back_sheet(double, 1e-9)
    opened = SurfaceMesh(np.asarray(box.vertices), np.asarray(box.faces[2:]))
    assert not needs_back_sheet(opened, 1e-9)


def test_sapien_loads_every_collision_piece_and_reports_a_missing_one(tmp_path: Path):
    pytest.importorskip("sapien", reason="SAPIEN is optional: pip install 'artiaug[sapien]'")
    rng = np.random.default_rng(0)
    asset = make_demo_asset("Scissors", rng, write_texture(tmp_path / "t.png", rng))
    out = convert(write_asset(make_sim_ready(asset, SimReadyConfig()), tmp_path / "src"), tmp_path / "out")
    urdf = (out / "mobility.urdf").read_text()
    pieces = re.findall(r'<collision>.*?filename="([^"]+)"', urdf, re.S)
    assert len(pieces) > len(asset.links)  # the handle rings are several convex pieces each
    check = validate_asset(out, ValidateConfig(sapien=True)).check("load_sapien")
    assert check.passed and f"{len(pieces)} collision shapes" in check.detail, check.detail
    (out / pieces[0]).unlink()
    check = validate_asset(out, ValidateConfig(sapien=True, pybullet=False)).check("load_sapien")
    assert not check.passed and f"{len(pieces) - 1} collision shapes loaded, {len(pieces)} in the file" in check.detail


def test_sapien_check_without_sapien_is_a_clear_error(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr("artiaug.validate.report.importlib.util.find_spec", lambda name: None)
    with pytest.raises(ValidationError, match="SAPIEN is not installed"):
        ValidateConfig(sapien=True)
    assert not ValidateConfig().sapien  # off by default: nothing to install for MuJoCo and PyBullet alone


def test_limit_mismatch_names_the_joint_and_both_ranges():
    joint = Joint("hinge", "revolute", "body", "lid", np.eye(4), lower=-1.5, upper=0.0)
    assert limit_mismatch(joint, -1.5 + 1e-7, 0.0, 1e-6) is None
    assert limit_mismatch(joint, -1.5, 0.25, 1e-6) == "joint 'hinge' limits [-1.5, 0.25], file [-1.5, 0]"


def test_a_folder_rewritten_in_place_is_validated_as_it_now_is(tmp_path: Path):
    """MuJoCo caches meshes by path: a sample exported again to the same folder (after correction)
    must be checked with its new meshes, not the ones it had. Here the lid's collision meshes are
    rewritten, byte for byte the same length and with the same time stamp (as when both writes
    fall within one second), first as they are and then moved into the body."""
    folder = convert(write_hinge(tmp_path / "free"), tmp_path / "free-out")
    lid = sorted((folder / "textured_objs").glob("lid-collision-*.obj"))
    meshes = [trimesh.load(f, process=False, force="mesh") for f in lid]

    def write(shift: float) -> None:
        for f, mesh in zip(lid, meshes, strict=True):
            moved = np.asarray(mesh.vertices) + np.array([0.0, shift, 0.0])
            rows = [f"v {x:+.6e} {y:+.6e} {z:+.6e}" for x, y, z in moved]
            rows += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces)]
            f.write_text("\n".join(rows) + "\n")
            os.utime(f, ns=(0, 10**18))

    config = ValidateConfig(pybullet=False)
    write(0.0)
    assert validate_asset(folder, config).check("sweep").passed
    write(-0.04)  # the lid now sits 4 cm into the body at rest and so through it as it swings
    report = validate_asset(folder, config)
    assert report.rest_contacts and max(report.rest_contacts.values()) > 0.05


def _chain(folder: Path, joints: int) -> Path:
    """A snake of ``joints`` + 1 boxes 0.08 m long, 0.1 m apart, each turning +-0.3 rad on the end of the last,
    clear of each other over every range."""
    (folder / "textured_objs").mkdir(parents=True)
    (folder / "textured_objs" / "box.obj").write_text(
        "v 0 -0.5 -0.5\nv 1 -0.5 -0.5\nv 1 0.5 -0.5\nv 0 0.5 -0.5\nv 0 -0.5 0.5\nv 1 -0.5 0.5\nv 1 0.5 0.5\n"
        "v 0 0.5 0.5\nf 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n")
    links = "".join(f'<link name="link_{k}"><visual><origin xyz="0.01 0 0"/><geometry><mesh '
                    f'filename="textured_objs/box.obj" scale="0.08 0.02 0.02"/></geometry></visual></link>'
                    for k in range(joints + 1))
    hinges = "".join(f'<joint name="joint_{k}" type="revolute"><origin xyz="0.1 0 0"/>'
                     f'<axis xyz="0 0 1"/><parent link="link_{k}"/><child link="link_{k + 1}"/>'
                     '<limit lower="-0.3" upper="0.3" effort="1" velocity="1"/></joint>' for k in range(joints))
    (folder / "mobility.urdf").write_text(f'<?xml version="1.0"?><robot name="chain">{links}{hinges}</robot>')
    (folder / "meta.json").write_text('{"model_cat": "Chain"}')
    return folder


def test_a_long_chain_is_swept_against_its_nearest_joints_and_driven_to_every_limit(tmp_path: Path):
    """A joint's sweep sets alone at their limits only the joints nearest it, so the sweep's cost grows with
    the joints and not their square; the driven dynamics reach every limit of a chain whose first joint
    carries all the others (computed torque: each joint follows at the same bandwidth)."""
    from artiaug.validate.run import movable_joints, neighbours, sweep_states

    out = convert(_chain(tmp_path / "c", 14), tmp_path / "out", collision="hull")
    model = load_mujoco(out / "mobility.urdf")
    joints = movable_joints(model)
    near = neighbours(model, joints, 8)
    assert [o.name for o in near["joint_7"]] == [f"joint_{k}" for k in range(3, 12) if k != 7]
    assert [o.name for o in near["joint_0"]] == [f"joint_{k}" for k in range(1, 9)]
    config = ValidateConfig(pybullet=False)
    per_joint = 1 + 2 * 8 + 2  # at rest, 8 neighbours at each limit, all the others at each limit
    assert sweep_states(model, config) == 14 * per_joint * config.steps
    assert sweep_states(model, dataclasses.replace(config, neighbours=13)) == 14 * (1 + 2 * 13 + 2) * config.steps
    notes: list[str] = []
    report = validate_asset(out, config, progress=notes.append)
    assert report.passed, report.summary()
    assert "sweeping joint_13" in notes and "driving joint_0" in notes and "driving joint_13" in notes



def test_a_long_damped_chain_is_driven_to_every_limit_though_mujoco_integrates_its_damping_implicitly(
        tmp_path: Path):
    """``convert`` damps every joint (its inertia about the axis over 1 s); MuJoCo's Euler step solves
    (M + h D) qacc = force, so a servo that asks for M qacc alone stops a 40-joint chain's joints at 77% to
    88% of their limits; asking for (M + h D) qacc, every joint reaches both limits, as with the damping
    integrated explicitly."""
    import mujoco

    from artiaug.validate.report import AssetReport
    from artiaug.validate.run import dynamics

    out = convert(_chain(tmp_path / "c", 40), tmp_path / "out", collision="hull")
    for explicit in (False, True):
        model = load_mujoco(out / "mobility.urdf")
        assert model.dof_damping.min() > 0
        if explicit:
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
        report = AssetReport(path=str(out), diagonal=1.0)
        dynamics(model, ValidateConfig(pybullet=False), report)
        assert report.check("dynamics").passed, report.check("dynamics").detail


def test_a_few_joints_are_each_swept_against_all_the_others(tmp_path: Path):
    from artiaug.validate.run import movable_joints, neighbours

    out = convert(_chain(tmp_path / "c", 4), tmp_path / "out", collision="hull")
    model = load_mujoco(out / "mobility.urdf")
    near = neighbours(model, movable_joints(model), 8)
    assert {j: [o.name for o in n] for j, n in near.items()} == {
        f"joint_{k}": [f"joint_{o}" for o in range(4) if o != k] for k in range(4)}


def test_convert_tells_its_progress(tmp_path: Path):
    notes: list[str] = []
    convert(write_hinge(tmp_path / "o"), tmp_path / "out", collision="hull", progress=notes.append)
    assert notes[0] == "reading" and "hulls" in notes and notes[-1] == "writing"


GENESIS = importlib.util.find_spec("genesis") is not None


@pytest.mark.skipif(not GENESIS, reason="Genesis is not installed (pip install 'artiaug[genesis]')")
def test_genesis_loads_a_converted_object_with_the_files_joints_and_limits(tmp_path: Path):
    from artiaug.validate.genesis_check import load_genesis

    folder = convert(write_hinge(tmp_path / "hinge"), tmp_path / "out", collision="hull")
    check = load_genesis(folder / "mobility.urdf", steps=20)
    assert check.passed and "1 movable joints, limits match" in check.detail, check.detail
    report = validate_asset(folder, ValidateConfig(genesis=True, pybullet=False))
    assert [c.name for c in report.checks][-1] == "load_genesis" and report.passed


@pytest.mark.skipif(GENESIS, reason="Genesis is installed: the missing-extra message cannot be shown")
def test_validate_genesis_without_genesis_is_one_line_naming_the_extra(tmp_path: Path):
    from typer.testing import CliRunner

    from artiaug.cli import app

    folder = convert(write_hinge(tmp_path / "hinge"), tmp_path / "out", collision="hull")
    result = CliRunner().invoke(app, ["validate", str(folder), "--genesis"])
    assert result.exit_code == 2 and "artiaug[genesis]" in result.output and "Traceback" not in result.output
