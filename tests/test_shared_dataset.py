"""Integration on the shared PartNet-Mobility sample: every object ingests, converts, loads and articulates;
the Scissors decompose into pieces that correspond and collide as the real shapes."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from artiaug.decompose.correspond import majority, own_piece
from artiaug.io.dataset import find_objects, load_object
from artiaug.io.pieces import read_correspondence, read_object_pieces
from artiaug.io.urdf import read_urdf
from artiaug.render import appearance_difference
from artiaug.stages.convert import convert, validate
from artiaug.stages.decompose import DecomposeSummary, decompose
from artiaug.stages.ingest import ingest
from artiaug.validate import ValidateConfig
from tests.conftest import assert_same_shape_and_joints

# SAPIEN comes with the dev extra; where it could not be installed the other simulators still count
SAPIEN = importlib.util.find_spec("sapien") is not None
LOADS = ("load_mujoco", "load_pybullet", *(("load_sapien",) if SAPIEN else ()))


@pytest.fixture(scope="module")
def converted(shared_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    out = tmp_path_factory.mktemp("converted")
    folders, skipped = find_objects(shared_dataset, None)
    assert not skipped
    return {f.name: (f, convert(f, out / f.name, collision="hull")) for f in folders}


def test_every_shared_object_ingests_by_category(shared_dataset: Path, tmp_path: Path):
    expected = {"Scissors": 4, "Laptop": 20, "Bucket": 12, "StorageFurniture": 5, "Refrigerator": 7, "Faucet": 6,
                "Microwave": 4, "TrashCan": 2, "Oven": 1}
    for category, count in expected.items():
        summary = ingest(shared_dataset, category, tmp_path / category)
        assert len(summary.objects) == count and not summary.skipped
        assert sum(len(g.members) for g in summary.groups) == count
    scissors = ingest(shared_dataset, "Scissors", tmp_path / "s")
    [group] = scissors.groups
    assert group.signature == "(revolute())" and group.part_keys == ["/", "/revolute:leg"]


def test_convert_preserves_geometry_and_joints(converted: dict[str, tuple[Path, Path]]):
    assert len(converted) == 61
    for source, out in converted.values():
        assert_same_shape_and_joints(load_object(source), read_urdf(out / "mobility.urdf"))


def test_no_shared_link_is_dense_enough_to_be_decimated_before_it_is_cut(shared_dataset: Path):
    """So the decimation of dense links changes no decomposition of the shared set."""
    from artiaug.decompose.convex import MAX_FACES, link_mesh

    folders, _ = find_objects(shared_dataset, None)
    densest = max(len(link_mesh(asset, name).faces) for asset in map(load_object, folders) for name in asset.links)
    assert 10_000 < densest <= MAX_FACES


def test_converted_textures_are_copied_and_referenced(converted: dict[str, tuple[Path, Path]]):
    _, out = converted["10449"]
    mtls = [p.read_text() for p in (out / "textured_objs").glob("*.mtl")]
    references = {line.split()[-1] for text in mtls for line in text.splitlines() if line.startswith("map_Kd")}
    assert references, "10449 is textured"
    for ref in references:
        assert (out / "textured_objs" / ref).resolve().is_file()


def test_every_converted_object_loads_and_articulates(converted: dict[str, tuple[Path, Path]]):
    reports = validate([out for _, out in converted.values()], ValidateConfig(steps=16, sapien=SAPIEN))
    for r in reports:
        for name in LOADS:
            check = r.check(name)
            assert check is not None and check.passed, f"{r.path}: {name}: {check and check.detail}"
    passed = sum(r.check("sweep").passed for r in reports)
    assert passed >= 40, f"only {passed}/61 pass the sweep with hull collision (44 measured)"
    # hulls that swallow a neighbouring part at rest (a bucket's handle inside the hull of its body) are
    # buried parts to the rest check, which no convex-piece original is (benchmarks/results/originals.json)
    for r in reports:
        assert r.check("rest").passed == (max(r.rest_contacts.values(), default=0.0) <= 0.05), r.path
    # driven, a part reaches both limits wherever the sweep finds nothing in its way
    stuck = [r.summary() for r in reports if r.check("sweep").passed and not r.check("dynamics").passed]
    assert not stuck, stuck


@pytest.fixture(scope="module")
def scissors_work(shared_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DecomposeSummary]:
    work = tmp_path_factory.mktemp("scissors-work")
    ingest(shared_dataset, "Scissors", work)
    return work, decompose(work)


def test_scissors_pieces_have_volume_and_counterparts(scissors_work: tuple[Path, DecomposeSummary]):
    work, summary = scissors_work
    assert len(summary.links) == 8 and all(1 <= len(lp.pieces) <= 16 for lp in summary.links)
    for lp in summary.links:
        for piece in lp.pieces:
            mesh = trimesh.Trimesh(piece.vertices, piece.faces, process=False)
            assert mesh.is_watertight and mesh.volume > 0, f"{lp.object_id}/{lp.link}"
    assert len(summary.transfers) == 12
    for t in summary.transfers:
        pair = read_correspondence(work, t.reference, t.other)
        assert len(pair.pieces) == t.pieces == len(read_object_pieces(work, t.reference).pieces)
        assert all(len(i) > 0 for i in pair.indices), f"{t.reference} -> {t.other}"
    assert summary.agreement() >= 0.9, f"part names agree for {summary.agreement():.1%} of pieces"


def test_scissors_disagreements_name_the_pieces_whose_part_names_differ(
        scissors_work: tuple[Path, DecomposeSummary]):
    work, summary = scissors_work
    assert sum(len(t.disagree) for t in summary.transfers) > 0  # 90.9%: some pieces do disagree
    for t in summary.transfers:
        ref, other = read_object_pieces(work, t.reference), read_object_pieces(work, t.other)
        pair = read_correspondence(work, t.reference, t.other)
        expected = []
        for j, piece in enumerate(pair.pieces):
            link = ref.piece_link[piece]
            of_link = np.flatnonzero(ref.piece_link == link)
            own = np.flatnonzero(ref.sample_link == link)
            on = own_piece(ref.samples[own], [ref.pieces[i] for i in of_link])
            mine = majority(ref.sample_labels[own], np.flatnonzero(on == np.flatnonzero(of_link == piece)[0]))
            theirs = majority(other.sample_labels, pair.indices[j])
            if mine and theirs and mine != theirs:
                expected.append((j, mine, theirs))
        assert t.disagree == expected, f"{t.reference} -> {t.other}"
    assert sum(summary.disagreements().values()) == sum(t.labels_compared - t.labels_agree for t in summary.transfers)


def test_scissors_with_piece_collision_load_and_pass(scissors_work: tuple[Path, DecomposeSummary], tmp_path: Path):
    folders = [Path(rec["folder"]) for rec in json.loads((scissors_work[0] / "ingest.json").read_text())["objects"]]
    reports = validate([convert(f, tmp_path / f.name) for f in folders], ValidateConfig(sapien=SAPIEN))
    for r in reports:
        for name in LOADS:
            assert r.check(name).passed, f"{r.path}: {r.check(name).detail}"
    assert sum(r.passed for r in reports) >= 3, [r.summary() for r in reports]


@pytest.mark.slow
@pytest.mark.parametrize(("category", "floor"), [("Bucket", 0.9), ("Laptop", 0.75)])
def test_correspondence_part_names_agree(shared_dataset: Path, tmp_path: Path, category: str, floor: float):
    # Laptop stays below 90% (76%) wherever its links are cut into several pieces: the hinge barrel is
    # named `shaft` on some laptops and is part of the frame, or absent, on others (docs/experiments.md, convex pieces)
    ingest(shared_dataset, category, tmp_path)
    summary = decompose(tmp_path)
    for t in summary.transfers:
        assert all(len(i) > 0 for i in read_correspondence(tmp_path, t.reference, t.other).indices)
    assert summary.agreement() >= floor, f"{category}: part names agree for {summary.agreement():.1%} of pieces"


@pytest.mark.slow
def test_piece_collision_passes_at_least_as_often_as_hulls(converted: dict[str, tuple[Path, Path]], tmp_path: Path):
    # per body pair: the measure under which hull blobs show up as contacts (both: docs/method.md, validation)
    config = ValidateConfig(contacts="bodies")
    hull = validate([out for _, out in converted.values()], config)
    pieces = validate([convert(source, tmp_path / name) for name, (source, _) in converted.items()],
                      ValidateConfig(contacts="bodies", sapien=SAPIEN))
    for r in pieces:
        assert all(r.check(name).passed for name in LOADS), r.summary()
    assert sum(r.passed for r in pieces) >= sum(r.passed for r in hull)


@pytest.mark.slow
def test_every_piece_of_the_61_objects_is_inside_its_cage(shared_dataset: Path):
    from artiaug.decompose.convex import DecomposeConfig
    from artiaug.deform.cage import fit_cage, winding_numbers
    from artiaug.stages.decompose import link_pieces

    folders, _ = find_objects(shared_dataset, None)
    found = link_pieces([load_object(f) for f in folders], DecomposeConfig())
    pieces = [p for lp in found for p in lp.pieces]
    assert len(found) == 142 and len(pieces) > 500
    for piece in pieces:
        cage = fit_cage(piece)
        assert cage.vertices.shape == (42, 3) and cage.faces.shape == (80, 3)
        assert (winding_numbers(piece.vertices, cage.vertices, cage.faces) > 0.5).all()


@pytest.mark.slow
def test_shared_scissors_augment_makes_valid_textured_new_shapes(shared_dataset: Path, tmp_path: Path):
    from dataclasses import replace

    from artiaug.settings import TrainSettings, load_settings
    from artiaug.stages.augment import augment

    settings = replace(load_settings("Scissors"), per_shape=5, train=TrainSettings(epochs=2, max_pairs=60))
    summary = augment(shared_dataset, "Scissors", tmp_path / "out", settings, work=tmp_path / "work", device="cpu")
    assert summary.shots == ["10449", "10495", "11080", "11100"] and summary.attempted == 20
    assert summary.passed >= 10, summary.reasons
    samples = json.loads((tmp_path / "out" / "report.json").read_text())["samples"]
    textured = 0
    for s in samples:
        if s["passed"]:
            folder = Path(s["path"])
            if list((shared_dataset / s["reference"] / "images").glob("*")):  # 10449 is the textured one
                assert list((folder / "images").glob("*")), "textures are exported"
                textured += 1
            reference = load_object(shared_dataset / s["reference"])
            sample = load_object(folder)
            assert sample.all_vertices().shape == reference.all_vertices().shape
            moved = abs(sample.all_vertices() - reference.all_vertices()).max()
            assert moved > 1e-3 * reference.bbox_diagonal(), "a new shape, not a copy"
    assert textured, "no passing sample of the textured reference"


def test_every_converted_object_looks_like_its_source(converted: dict[str, tuple[Path, Path]]):
    """Rendered at rest from three views with the same camera, each converted object matches its source
    within 3 of 255 (mean absolute pixel difference): no texture lost, no sheet fighting its face. (The
    visual meshes are written the same whatever the collision mode.)"""
    differences = {name: max(appearance_difference(load_object(source), load_object(out)))
                   for name, (source, out) in converted.items()}
    worst = sorted(differences.items(), key=lambda kv: -kv[1])[:5]
    assert all(d < 3.0 for d in differences.values()), worst


def test_the_wire_like_parts_of_the_61_objects_are_bucket_handles_and_every_laptop_part_is_a_plate(
        shared_dataset: Path):
    """Wire-like (moved by one affine map in samples) are the handles of 11 of the 12 buckets; no lid,
    door, drawer, blade, lever or the other bucket's broad handle is. Plate-like (kept flat) are both
    parts of every laptop; no bucket body or refrigerator body is."""
    from artiaug.compose import plate_normal, wire_like
    from artiaug.ingest import parts

    folders, _ = find_objects(shared_dataset, None)
    wires, plates, solid = [], {}, []
    for folder in folders:
        asset = load_object(folder)
        tree = parts(asset)
        wires += [(asset.category, part.label) for part in tree[1:] if wire_like(asset, part)]
        flat = [plate_normal(asset, part) is not None for part in tree]
        plates.setdefault(asset.category, []).append(all(flat))
        solid += [asset.category] if not flat[0] and asset.category in ("Bucket", "Refrigerator") else []
    assert len(folders) == 61
    assert wires == [("Bucket", "handle")] * 11
    assert all(plates["Laptop"]) and len(plates["Laptop"]) >= 20
    assert solid.count("Bucket") == 12 and solid.count("Refrigerator") == len(plates["Refrigerator"])
