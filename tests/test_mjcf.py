"""MJCF export: model.xml compiles to the same bodies, joints, limits, damping, masses and collision geoms
as mobility.urdf does, looks as the asset does, and a folder moved whole still loads."""

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from artiaug import render
from artiaug.cli import app
from artiaug.io.dataset import load_object
from artiaug.io.export import write_asset
from artiaug.io.mjcf import COLLISION_GROUP, MJCF_NAME, VISUAL_GROUP
from artiaug.simready import SimReadyConfig, joint_damping, make_sim_ready
from artiaug.validate import validate_asset
from artiaug.validate.mjcf_check import load_mjcf

runner = CliRunner()

SCISSORS = ("10449", "10495", "11080", "11100")
DRAWERS = "46230"  # a cabinet of three drawers on prismatic joints


def _urdf_model(folder: Path):
    spec = mujoco.MjSpec.from_file(str(folder / "mobility.urdf"))
    spec.compiler.fusestatic = False  # keep every link a body of its own, as model.xml does
    return spec.compile()


def _export(source: Path, out: Path) -> Path:
    return write_asset(make_sim_ready(load_object(source), SimReadyConfig()), out, mjcf=True)


@pytest.mark.parametrize("object_id", [*SCISSORS, DRAWERS])
def test_mjcf_compiles_to_what_the_urdf_compiles_to(shared_dataset: Path, tmp_path: Path, object_id: str):
    folder = _export(shared_dataset / object_id, tmp_path / object_id)
    urdf = _urdf_model(folder)
    mjcf = mujoco.MjModel.from_xml_path(str(folder / MJCF_NAME))

    def bodies(m):
        return [(m.body(b).name, m.body(int(m.body_parentid[b])).name) for b in range(m.nbody)]

    assert bodies(mjcf) == bodies(urdf)
    np.testing.assert_allclose(mjcf.body_mass, urdf.body_mass, rtol=1e-5)
    np.testing.assert_allclose(mjcf.body_inertia, urdf.body_inertia, rtol=1e-4, atol=1e-12)
    assert [mjcf.joint(j).name for j in range(mjcf.njnt)] == [urdf.joint(j).name for j in range(urdf.njnt)]
    np.testing.assert_array_equal(mjcf.jnt_type, urdf.jnt_type)
    np.testing.assert_array_equal(mjcf.jnt_limited, urdf.jnt_limited)
    np.testing.assert_allclose(mjcf.jnt_range, urdf.jnt_range, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mjcf.jnt_axis, urdf.jnt_axis, atol=1e-6)
    np.testing.assert_allclose(mjcf.dof_damping, urdf.dof_damping, rtol=1e-5)
    assert (mjcf.dof_damping > 0).all()

    def collision_geoms(m):  # per body
        colliding = m.geom_contype != 0
        return [int(((m.geom_bodyid == b) & colliding).sum()) for b in range(m.nbody)]

    assert collision_geoms(mjcf) == collision_geoms(urdf)
    assert load_mjcf(folder).passed, load_mjcf(folder).detail
    collides = mjcf.geom_contype != 0
    assert (mjcf.geom_group[collides] == COLLISION_GROUP).all()
    assert (mjcf.geom_group[~collides] == VISUAL_GROUP).all() and (mjcf.geom_conaffinity[~collides] == 0).all()
    # the same poses through the whole range: bodies where the URDF puts them at each joint's limits
    a, b = mujoco.MjData(mjcf), mujoco.MjData(urdf)
    for q in (mjcf.jnt_range[:, 0], mjcf.jnt_range[:, 1]):
        a.qpos[:], b.qpos[:] = q, q
        mujoco.mj_kinematics(mjcf, a)
        mujoco.mj_kinematics(urdf, b)
        np.testing.assert_allclose(a.xpos, b.xpos, atol=1e-5)
        np.testing.assert_allclose(a.geom_xpos[collides], b.geom_xpos[urdf.geom_contype != 0], atol=1e-5)


@pytest.mark.parametrize("object_id", ["10449", "40147"])  # wood-textured cabinet: several materials per visual
def test_mjcf_looks_as_the_asset_does(shared_dataset: Path, tmp_path: Path, object_id: str):
    folder = _export(shared_dataset / object_id, tmp_path / object_id)
    assert max(render.model_difference(load_object(folder), folder / MJCF_NAME, size=128)) < 3.0


def test_a_folder_moved_whole_still_loads_and_jpeg_textures_have_png_copies(shared_dataset: Path, tmp_path: Path):
    folder = _export(shared_dataset / "10449", tmp_path / "a")
    moved = shutil.move(str(folder), str(tmp_path / "elsewhere"))
    model = mujoco.MjModel.from_xml_path(str(Path(moved) / MJCF_NAME))
    assert model.ntex >= 1
    text = (Path(moved) / MJCF_NAME).read_text()
    assert str(tmp_path) not in text and ".jpg" not in text
    assert sorted(p.stem for p in (Path(moved) / "images").glob("*.png")) == sorted(
        p.stem for p in (Path(moved) / "images").glob("*.jpg"))


@pytest.mark.parametrize("object_id", ["10449", DRAWERS])
def test_joint_damping_is_the_carried_inertia_over_the_damping_time(shared_dataset: Path, tmp_path: Path,
                                                                    object_id: str):
    """MuJoCo's own mass matrix at rest gives each joint's carried inertia (kg m^2 about a hinge's axis,
    kg along a slide's): the damping is that over the damping time."""
    asset = load_object(shared_dataset / object_id)
    sim = make_sim_ready(asset, SimReadyConfig(damping_time=0.5))
    model = _urdf_model(write_asset(sim, tmp_path / "a"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for j in range(model.njnt):
        dof = int(model.jnt_dofadr[j])
        unit, column = np.zeros(model.nv), np.zeros(model.nv)
        unit[dof] = 1.0
        mujoco.mj_mulM(model, data, column, unit)
        assert sim.damping[model.joint(j).name] == pytest.approx(column[dof] / 0.5, rel=1e-4)
    assert set(joint_damping(asset, sim.inertials, 0.0).values()) == {0.0}
    undamped = write_asset(make_sim_ready(asset, SimReadyConfig(damping_time=0.0)), tmp_path / "undamped")
    assert "dynamics" not in (undamped / "mobility.urdf").read_text()


def test_convert_writes_mjcf_on_request_and_refuses_unknown_formats(hinge_dir: Path, tmp_path: Path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["convert", str(hinge_dir), str(out), "--collision", "hull", "--format", "mjcf"])
    assert result.exit_code == 0, result.output
    assert mujoco.MjModel.from_xml_path(str(out / MJCF_NAME)).njnt == 1 and (out / "mobility.urdf").is_file()
    result = runner.invoke(app, ["convert", str(hinge_dir), str(tmp_path / "plain"), "--collision", "hull",
                                 "--format", "urdf"])
    assert result.exit_code == 0 and not (tmp_path / "plain" / MJCF_NAME).exists(), result.output
    for bad in ("usd", "urdf,usd", ""):
        result = runner.invoke(app, ["convert", str(hinge_dir), str(tmp_path / "bad"), "--collision", "hull",
                                     "--format", bad])
        assert result.exit_code == 2 and "--format" in result.output, result.output
        assert not (tmp_path / "bad").exists()


def test_validation_fails_an_mjcf_that_is_not_the_object_its_urdf_is(shared_dataset: Path, tmp_path: Path):
    folder = _export(shared_dataset / DRAWERS, tmp_path / "a")
    text = (folder / MJCF_NAME).read_text()
    model = mujoco.MjModel.from_xml_path(str(folder / MJCF_NAME))
    upper = f'{model.jnt_range[0, 1]:g}"'
    assert upper in text
    (folder / MJCF_NAME).write_text(text.replace(upper, f'{2 * model.jnt_range[0, 1]:g}"', 1))
    report = validate_asset(folder)
    check = next(c for c in report.checks if c.name == "load_mjcf")
    assert not check.passed and "joint limits differ" in check.detail and not report.passed
    (folder / MJCF_NAME).write_text("<mujoco><worldbody><body name='x'/></worldbody>")
    check = load_mjcf(folder)
    assert not check.passed and "does not compile" in check.detail


def test_a_root_link_named_world_is_mujocos_world_and_a_clash_below_it_is_one_line(tmp_path: Path):
    from tests.conftest import HINGE_URDF, write_hinge

    rooted = write_hinge(tmp_path / "rooted", HINGE_URDF.replace('"base"', '"world"'))
    args = ["--collision", "hull", "--format", "mjcf"]
    result = runner.invoke(app, ["convert", str(rooted), str(tmp_path / "a"), *args])
    assert result.exit_code == 0, result.output
    assert load_mjcf(tmp_path / "a").passed, load_mjcf(tmp_path / "a").detail
    below = write_hinge(tmp_path / "below", HINGE_URDF.replace('"body"', '"world"'))
    result = runner.invoke(app, ["convert", str(below), str(tmp_path / "b"), *args])
    assert result.exit_code == 2 and "model.xml" in result.output and "Traceback" not in result.output, result.output
    assert not (tmp_path / "b").exists()
