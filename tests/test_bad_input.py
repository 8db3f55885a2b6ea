"""A corpus of broken inputs: each must give an ArtiaugError naming file, element and fix, and write nothing."""

import json
from pathlib import Path

import numpy as np
import pytest

from artiaug.asset import Asset, Joint, Link
from artiaug.errors import ArtiaugError, DatasetError, MeshError, UrdfError
from artiaug.ingest import build_groups
from artiaug.stages.convert import convert
from artiaug.stages.ingest import ingest
from tests.conftest import HINGE_URDF, write_hinge

MESH = '<mesh filename="textured_objs/box.obj" scale="0.1 0.1 0.1"/>'

CASES = {
    "malformed_xml": (HINGE_URDF.replace("</robot>", ""), UrdfError, "malformed XML", "line"),
    "xml_entity": ('<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
                   + HINGE_URDF.split("\n", 1)[1].replace('name="hinge"', 'name="&x;"', 1),
                   UrdfError, "DOCTYPE", "<!DOCTYPE>"),
    "external_dtd": ('<?xml version="1.0"?>\n<!DOCTYPE robot SYSTEM "http://example.invalid/robot.dtd">\n'
                     + HINGE_URDF.split("\n", 1)[1], UrdfError, "DOCTYPE", "<!DOCTYPE>"),
    "mesh_escapes_folder": (HINGE_URDF.replace(MESH, '<mesh filename="../../x.obj"/>', 1), MeshError,
                            "leaves the object folder", "link 'body' <visual> 0"),
    "mesh_absolute": (HINGE_URDF.replace(MESH, '<mesh filename="/etc/x.obj"/>', 1), MeshError, "absolute path",
                      "link 'body' <visual> 0"),
    "mesh_missing": (HINGE_URDF.replace(MESH, '<mesh filename="textured_objs/none.obj"/>', 1), MeshError,
                     "does not exist", "link 'body' <visual> 0"),
    "unknown_link": (HINGE_URDF.replace('<child link="lid"/>', '<child link="nolink"/>'), UrdfError,
                     "'nolink' is not defined", "joint 'hinge'"),
    "two_parents": (HINGE_URDF.replace("</robot>", '<joint name="extra" type="fixed"><parent link="base"/>'
                                                   '<child link="lid"/></joint></robot>'), UrdfError,
                    "two parents", "joint 'extra'"),
    "cycle": (HINGE_URDF.replace('<joint name="fix" type="fixed"><parent link="base"/><child link="body"/>',
                                 '<joint name="fix" type="fixed"><parent link="lid"/><child link="body"/>')
              .replace('<link name="base"/>', ""), UrdfError, "cycle", "<robot>"),
    "lower_above_upper": (HINGE_URDF.replace('lower="-1.5" upper="0"', 'lower="1" upper="0"'), UrdfError,
                          "above upper", "joint 'hinge' <limit>"),
    "nan_origin": (HINGE_URDF.replace('<origin xyz="0.1 0.1 0"/>', '<origin xyz="nan 0.1 0"/>'), UrdfError,
                   "NaN", "joint 'hinge' <origin xyz>"),
    "unknown_joint_type": (HINGE_URDF.replace('type="revolute"', 'type="planar"'), UrdfError, "not supported",
                           "joint 'hinge'"),
}


def _assert_clear(exc: ArtiaugError, folder: Path, needle: str, element: str) -> None:
    text = str(exc)
    assert needle in text
    assert element in text, text
    assert exc.fix, "the message must say what to do"
    assert exc.path is not None and str(folder) in str(exc.path.resolve())


@pytest.mark.parametrize("case", sorted(CASES))
def test_broken_urdf(case: str, tmp_path: Path):
    urdf, kind, needle, element = CASES[case]
    folder = write_hinge(tmp_path / "obj", urdf)
    out = tmp_path / "out"
    with pytest.raises(kind) as info:
        convert(folder, out)
    _assert_clear(info.value, folder.resolve(), needle, element)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obj"], "nothing half-written beside the output"
    assert "root:" not in str(info.value)  # the entity was not expanded into the message


@pytest.mark.parametrize(("content", "needle"), [("", "no vertices or no faces"),
                                                 ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN"),
                                                 ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "does not exist")])
def test_broken_obj(content: str, needle: str, tmp_path: Path):
    folder = write_hinge(tmp_path / "obj")
    (folder / "textured_objs" / "box.obj").write_text(content)
    out = tmp_path / "out"
    with pytest.raises(MeshError) as info:
        convert(folder, out)
    assert needle in str(info.value)
    assert "box.obj" in str(info.value) and info.value.fix
    assert not out.exists()


def test_category_with_no_objects(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    with pytest.raises(DatasetError) as info:
        ingest(tmp_path / "data", "Scissors", tmp_path / "work")
    assert "Scissors" in str(info.value) and "model_cat" in str(info.value)
    assert not (tmp_path / "work").exists()


def test_single_object_of_another_category(tmp_path: Path):
    folder = write_hinge(tmp_path / "1")
    with pytest.raises(DatasetError, match="not a 'Scissors'"):
        ingest(folder, "Scissors", tmp_path / "work")


def test_broken_object_is_skipped_with_reason(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    write_hinge(tmp_path / "data" / "2", HINGE_URDF.replace("</robot>", ""))
    summary = ingest(tmp_path / "data", "Box", tmp_path / "work")
    assert [o.object_id for o in summary.objects] == ["1"]
    assert len(summary.skipped) == 1 and "malformed XML" in summary.skipped[0].reason
    assert (tmp_path / "work" / "ingest.json").is_file()


def test_mixed_kinematic_structures_are_grouped_not_crashed_on(tmp_path: Path):
    write_hinge(tmp_path / "data" / "1")
    write_hinge(tmp_path / "data" / "2", HINGE_URDF.replace('type="revolute"', 'type="prismatic"')
                .replace('<axis xyz="0 1 0"/>', '<axis xyz="1 0 0"/>').replace('lower="-1.5"', 'lower="-0.05"'))
    write_hinge(tmp_path / "data" / "3")
    summary = ingest(tmp_path / "data", "Box", tmp_path / "work")
    assert sorted(len(g.members) for g in summary.groups) == [1, 2]
    assert {g.signature for g in summary.groups} == {"(revolute())", "(prismatic())"}


def test_assets_with_different_structures_cannot_be_matched():
    a = Asset("a", {"r": Link("r"), "c": Link("c")}, [Joint("j", "revolute", "r", "c", np.eye(4), lower=-1)])
    b = Asset("b", {"r": Link("r"), "c": Link("c")}, [Joint("j", "prismatic", "r", "c", np.eye(4), lower=-1)])
    assert len(build_groups([a, b])) == 2


BAD_NUMBERS = [
    (["validate", "{obj}", "--tolerance", "nan"], "--tolerance"),
    (["validate", "{obj}", "--tolerance", "0"], "--tolerance"),
    (["validate", "{obj}", "--steps", "0"], "--steps"),
    (["convert", "{obj}", "{out}", "--density", "-1"], "--density"),
    (["convert", "{obj}", "{out}", "--density", "inf"], "--density"),
    (["convert", "{obj}", "{out}", "--damping-time", "-1"], "--damping-time"),
    (["convert", "{obj}", "{out}", "--damping-time", "nan"], "--damping-time"),
    (["convert", "{obj}", "{out}", "--threshold", "0"], "--threshold"),
    (["convert", "{obj}", "{out}", "--threshold", "nan"], "--threshold"),
    (["convert", "{obj}", "{out}", "--threshold", "5"], "--threshold"),
    (["augment", "{data}", "--category", "Test", "--seed", "-1", "--out", "{out}", "--work", "{work}"], "--seed"),
    (["augment", "{data}", "--category", "Test", "--seed", "4294967296", "--out", "{out}", "--work", "{work}"],
     "--seed"),
    (["augment", "{data}", "--category", "Test", "--per-shape", "0", "--out", "{out}", "--work", "{work}"],
     "--per-shape"),
    (["augment", "{data}", "--category", "Test", "--shots", "1", "--out", "{out}", "--work", "{work}"], "--shots"),
    (["augment", "{data}", "--category", "Test", "--jobs", "0", "--out", "{out}", "--work", "{work}"], "--jobs"),
    (["convert", "{obj}", "{out}", "--max-pieces", "0"], "--max-pieces"),
    (["demo-data", "{out}", "--seed", "-1"], "--seed"),
    (["demo-data", "{out}", "--count", "0"], "--count"),
    (["pretrain", "--out", "{out}", "--seed", "-1"], "--seed"),
    (["pretrain", "--out", "{out}", "--epochs", "0"], "--epochs"),
    (["train", "--work", "{work}", "--seed", "-1"], "--seed"),
    (["sync", "--work", "{work}", "--seed", "-1"], "--seed"),
    (["evaluate", "{data}", "--category", "Test", "--seeds", "0,-1", "--out", "{out}"], "--seeds"),
    (["tune", "{data}", "--category", "Test", "--grid", "sync.spread=1", "--draws", "0", "--out", "{out}"], "--draws"),
]


@pytest.mark.parametrize(("args", "option"), BAD_NUMBERS,
                         ids=[f"{a[0]} {o} {a[a.index(o) + 1]}" for a, o in BAD_NUMBERS])
def test_a_numeric_option_out_of_range_is_one_line_naming_it(args: list[str], option: str, tmp_path: Path):
    from typer.testing import CliRunner

    from artiaug.cli import app

    obj = write_hinge(tmp_path / "ds" / "hinge")
    filled = [a.format(obj=obj, out=tmp_path / "out", data=tmp_path / "ds", work=tmp_path / "work") for a in args]
    result = CliRunner().invoke(app, filled)
    assert result.exit_code == 2, result.output
    assert option in result.output and "Traceback" not in result.output
    assert len([line for line in result.output.splitlines() if line.strip()]) == 1, result.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text", ["[validate]\ntolerance = nan\n", "[sync]\nspread = -1.0\n",
                                  "[sync]\ncomponents = 0\n", "[train]\nepochs = 0\n", "[train]\nlr = inf\n"])
def test_a_setting_out_of_range_is_refused_where_it_is_written(text: str, tmp_path: Path):
    from artiaug.settings import load_settings, with_setting

    path = tmp_path / "bad.toml"
    path.write_text(text)
    table, line = text.strip().split("\n")
    key, value = (part.strip() for part in line.split("="))
    with pytest.raises(ArtiaugError, match=key) as caught:
        load_settings("Test", path)
    assert str(path) in str(caught.value) and f"[{table[1:-1]}]" in str(caught.value)
    with pytest.raises(ArtiaugError, match=key) as caught:  # the same value given to tune's --grid
        with_setting(load_settings("Test"), f"{table[1:-1]}.{key}", value)
    assert str(caught.value).count("--grid") == 1


def test_a_limit_without_lower_or_upper_is_an_error_not_a_locked_joint(tmp_path: Path):
    folder = write_hinge(tmp_path / "o", HINGE_URDF.replace('lower="-1.5" upper="0"', 'upper="0"'))
    from artiaug.io.dataset import load_object

    with pytest.raises(UrdfError, match="needs both lower and upper") as caught:
        load_object(folder)
    _assert_clear(caught.value, folder, "lower and upper", "joint 'hinge' <limit>")


def test_a_joint_with_an_empty_range_is_read_as_fixed_where_it_is_locked(tmp_path: Path, caplog):
    from artiaug.io.dataset import load_object

    moving = load_object(write_hinge(tmp_path / "a"))
    locked = load_object(write_hinge(tmp_path / "b", HINGE_URDF.replace('lower="-1.5" upper="0"',
                                                                         'lower="-0.7" upper="-0.7"')))
    joint = next(j for j in locked.joints if j.name == "hinge")
    assert joint.type == "fixed" and "cannot move" in caplog.text
    frames = moving.link_transforms({"hinge": -0.7})
    np.testing.assert_allclose(locked.link_transforms()["lid"], frames["lid"], atol=1e-12)
    slide = load_object(write_hinge(tmp_path / "c", HINGE_URDF.replace('type="revolute"', 'type="prismatic"').replace(
        'lower="-1.5" upper="0"', 'lower="0.02" upper="0.02"')))
    joint = next(j for j in slide.joints if j.name == "hinge")
    assert joint.type == "fixed"
    moved = slide.link_transforms()["lid"][:3, 3] - moving.link_transforms()["lid"][:3, 3]
    np.testing.assert_allclose(moved, moving.link_transforms()["body"][:3, :3] @ [0.0, 0.0, 0.02], atol=1e-12)


def test_a_robot_with_no_geometry_fails_validation_and_one_of_primitives_is_measured(tmp_path: Path):
    from artiaug.validate import validate_asset

    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "mobility.urdf").write_text('<robot name="e"><link name="base"/></robot>')
    report = validate_asset(tmp_path / "empty")
    assert not report.passed and "no geometry" in " ".join(c.detail for c in report.checks)
    with pytest.raises(DatasetError, match="no link has any geometry"):  # nor does convert write one
        convert(tmp_path / "empty", tmp_path / "converted", collision="hull")
    assert not (tmp_path / "converted").exists()
    (tmp_path / "boxes").mkdir()
    (tmp_path / "boxes" / "mobility.urdf").write_text("""<?xml version="1.0"?>
<robot name="boxes">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="lid"><collision><origin xyz="0 0 0.2"/><geometry><box size="0.1 0.1 0.02"/></geometry></collision></link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="lid"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="1" effort="1" velocity="1"/></joint>
</robot>""")
    report = validate_asset(tmp_path / "boxes")
    assert report.diagonal > 0.2 and report.passed, report


BAD_META = {"null": ('{"model_cat": null}', "names no category"), "list": ('{"model_cat": ["Box"]}', "model_cat"),
            "deep": ('{"a": ' * 100000 + "1" + "}" * 100000, "nested"), "number": ('{"model_cat": 3}', "model_cat"),
            "empty": ('{"model_cat": ""}', "names no category"), "missing": (None, "names no category")}


@pytest.mark.parametrize(("meta", "needle"), list(BAD_META.values()), ids=list(BAD_META))
def test_a_meta_json_that_names_no_category_is_skipped_with_its_reason(meta: str | None, needle: str, tmp_path: Path,
                                                                      caplog):
    """Ingest skips it, saying why; convert, which needs no category, says it names none and writes none
    (not "None")."""
    good = write_hinge(tmp_path / "ds" / "good")
    bad = write_hinge(tmp_path / "ds" / "bad")
    if meta is None:
        (bad / "meta.json").unlink()
    else:
        (bad / "meta.json").write_text(meta)
    summary = ingest(tmp_path / "ds", "Box", tmp_path / "work")
    assert [o.object_id for o in summary.objects] == [good.name]
    assert any(needle in s.reason for s in summary.skipped if s.folder.name == "bad"), summary.skipped
    if needle == "names no category":
        out = convert(bad, tmp_path / "out", collision="hull")
        assert "names no category" in caplog.text
        assert json.loads((out / "meta.json").read_text())["model_cat"] == ""


GEOMETRY = {
    "vertex_at_1e30": ("v 1e30 0 0", None, MeshError, "from the object's origin"),
    "scale_1e150": (None, '<mesh filename="textured_objs/box.obj" scale="1e150 1e150 1e150"/>', MeshError,
                    "from the object's origin"),
    "negative_box": (None, '<box size="0.1 -0.1 0.1"/>', UrdfError, "negative size"),
    "sliver_5_km_out": ("v 5000 0 0", None, MeshError, "times the median size of its visuals"),
}


@pytest.mark.parametrize("case", sorted(GEOMETRY))
def test_geometry_no_simulator_can_use_is_an_input_error_naming_the_file(case: str, tmp_path: Path):
    from artiaug.io.dataset import load_object

    vertex, mesh, error, needle = GEOMETRY[case]
    folder = write_hinge(tmp_path / "o", HINGE_URDF.replace(MESH, mesh, 1) if mesh else HINGE_URDF)
    if vertex:
        (folder / "textured_objs" / "far.obj").write_text(f"v 0 0 0\nv 1 0 0\n{vertex}\nv 0 1 0\nf 1 2 4\nf 1 3 4\n")
        (folder / "mobility.urdf").write_text(HINGE_URDF.replace(
            "</link>", '<visual><geometry><mesh filename="textured_objs/far.obj"/></geometry></visual></link>', 1))
    with pytest.raises(error, match=needle) as caught:
        load_object(folder)
    assert "link 'body' <visual>" in str(caught.value) and caught.value.fix


LID_MESH = '<mesh filename="textured_objs/box.obj" scale="0.1 0.02 0.1"/>'


def test_a_part_whose_every_visual_collapses_or_flies_off_is_an_input_error(tmp_path: Path):
    """A lid whose only visual is scaled by 1e-300 would vanish from the asset and still validate; a joint
    placed 1e200 m out carries its part there: both are errors naming the file and the visual."""
    from artiaug.io.dataset import load_object

    tiny = write_hinge(tmp_path / "tiny", HINGE_URDF.replace(LID_MESH, LID_MESH.replace("0.1 0.02 0.1", "1e-300 1e-300 "
                                                                                         "1e-300")))
    with pytest.raises(MeshError, match="every visual of link 'lid' has no area") as caught:
        load_object(tiny)
    assert "link 'lid' <visual> 0" in str(caught.value) and caught.value.fix
    far = write_hinge(tmp_path / "far", HINGE_URDF.replace('<origin xyz="0.1 0.1 0"/>', '<origin xyz="1e200 0.1 0"/>'))
    with pytest.raises(MeshError, match="from the object's origin") as caught:
        load_object(far)
    assert "link 'lid' <visual> 0" in str(caught.value) and "<origin>" in caught.value.fix


def test_a_box_or_cylinder_with_a_zero_size_is_read_with_a_warning(tmp_path: Path, caplog):
    from artiaug.io.dataset import load_object

    for shape in ('<box size="0 0.1 0.1"/>', '<cylinder radius="0.05" length="0"/>'):
        caplog.clear()
        folder = write_hinge(tmp_path / shape[1:4], HINGE_URDF.replace(
            "</link>", f'<visual><geometry>{shape}</geometry></visual></link>', 1))
        assert len(load_object(folder).links["body"].visuals) == 2
        assert "with a zero size" in caplog.text and "is flat" in caplog.text


def test_a_visual_with_no_area_is_left_out_with_a_warning(tmp_path: Path, caplog):
    from artiaug.io.dataset import load_object

    folder = write_hinge(tmp_path / "o", HINGE_URDF.replace(
        "</link>", '<visual><geometry><sphere radius="0"/></geometry></visual></link>', 1))
    asset = load_object(folder)
    assert len(asset.links["body"].visuals) == 1 and "no area" in caplog.text
    out = convert(folder, tmp_path / "out", collision="hull")
    from artiaug.validate import validate_asset

    assert validate_asset(out).passed


def test_a_microscopic_flat_visual_is_left_out_not_given_a_far_back_sheet(tmp_path: Path, caplog):
    """A triangle of 0.1 um has an area, but no back sheet within the object reaches MuJoCo's least volume."""
    import trimesh

    from artiaug.validate import validate_asset

    folder = write_hinge(tmp_path / "o", HINGE_URDF.replace(
        "</link>", '<visual><geometry><mesh filename="textured_objs/speck.obj"/></geometry></visual></link>', 1))
    (folder / "textured_objs" / "speck.obj").write_text("v 0 0 0\nv 1e-7 0 0\nv 0 1e-7 0\nf 1 2 3\n")
    out = convert(folder, tmp_path / "out", collision="hull")
    assert "too small to be given a volume" in caplog.text
    assert validate_asset(out).passed
    reach = max(float(np.abs(trimesh.load(p, force="mesh", process=False).vertices).max())
                for p in (out / "textured_objs").glob("*-visual-*.obj"))
    assert reach < 1.0


def test_an_asset_whose_joint_moves_beyond_its_file_limits_in_mujoco_fails(tmp_path: Path):
    """MuJoCo reads an empty range (lower == upper) as no limit at all, so the joint turns freely."""
    from artiaug.validate import validate_asset

    out = convert(write_hinge(tmp_path / "o"), tmp_path / "out", collision="hull")
    loaded = next(c for c in validate_asset(out).checks if c.name == "load_mujoco")
    assert loaded.passed and "limits as in the file" in loaded.detail
    urdf = out / "mobility.urdf"
    urdf.write_text(urdf.read_text().replace('lower="-1.5" upper="0.0"', 'lower="0" upper="0"'))
    report = validate_asset(out)
    loaded = next(c for c in report.checks if c.name == "load_mujoco")
    assert not report.passed and not loaded.passed
    assert "joint 'hinge' moves freely in MuJoCo" in loaded.detail and "make it fixed" in loaded.detail


def test_a_mimic_joint_is_read_with_a_warning(tmp_path: Path, caplog):
    from artiaug.io.dataset import load_object

    folder = write_hinge(tmp_path / "o", HINGE_URDF.replace('<child link="lid"/>',
                                                            '<child link="lid"/><mimic joint="fix"/>'))
    assert load_object(folder).joints and "<mimic> is not supported" in caplog.text


@pytest.mark.parametrize("record", ['{"category": "X"}', "{", '{"category": "X", "groups": 3}'],
                         ids=["missing_keys", "truncated", "wrong_kind"])
def test_a_damaged_ingest_record_names_the_stage_to_rerun(record: str, tmp_path: Path):
    from typer.testing import CliRunner

    from artiaug.cli import app

    (tmp_path / "ingest.json").write_text(record)
    result = CliRunner().invoke(app, ["decompose", "--work", str(tmp_path)])
    assert result.exit_code == 2 and "artiaug ingest" in result.output, result.output
    assert "Traceback" not in result.output
