"""No command can destroy data: outputs kept apart from inputs, concurrent writes, file names, interrupts."""

import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from artiaug.cli import app
from artiaug.errors import ArtiaugError, ExportError
from artiaug.io import export
from artiaug.io.dataset import load_object
from artiaug.io.export import link_stems, write_asset
from artiaug.simready import SimReadyConfig, make_sim_ready
from tests.conftest import HINGE_URDF, write_hinge

runner = CliRunner()


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _staging(parent: Path) -> list[Path]:
    return list(parent.glob(".*.tmp"))


def _interrupt(run: subprocess.Popen, sig: int, ready: Callable[[], bool], what: str) -> None:
    """Send ``sig`` to ``run`` once ``ready()`` (skip the test if it finished first); check that it
    stops within seconds with the shell's status for the signal and one line, no traceback."""
    deadline = time.time() + 600
    while run.poll() is None and time.time() < deadline and not ready():
        time.sleep(0.05)
    if run.poll() is not None:
        pytest.skip(f"{what} finished before it could be interrupted")
    run.send_signal(sig)
    stopped = time.time()
    output, _ = run.communicate(timeout=60)
    assert time.time() - stopped < 10, "waited for the queued work"
    assert run.returncode == (143 if sig == signal.SIGTERM else 130), output
    assert "stopped" in output and "Traceback" not in output


@pytest.fixture()
def dataset(tmp_path: Path) -> Path:
    data = tmp_path / "ds"
    write_hinge(data / "hinge")
    return data


def test_convert_refuses_an_output_that_is_holds_or_lies_inside_its_input(dataset: Path):
    before = _files(dataset)
    obj = dataset / "hinge"
    for out in (obj, dataset, obj / "converted"):
        result = runner.invoke(app, ["convert", str(obj), str(out), "--force", "--collision", "hull"])
        assert result.exit_code == 2, result.output
        assert "OUT_DIR" in result.output and "OBJECT_DIR" in result.output
        assert _files(dataset) == before, f"convert into {out} changed the input"


def test_augment_and_evaluate_refuse_out_or_work_over_the_data(dataset: Path, tmp_path: Path):
    before = _files(dataset)
    cases = [["--out", str(dataset), "--work", str(tmp_path / "w")],
             ["--out", str(tmp_path), "--work", str(tmp_path / "w")],  # --out holds the data and the work
             ["--out", str(tmp_path / "o"), "--work", str(dataset / "w")],
             ["--out", str(tmp_path / "o"), "--work", str(tmp_path / "o")]]
    for command in ("augment", "evaluate"):
        for extra in cases:
            result = runner.invoke(app, [command, str(dataset), "--category", "Test", *extra,
                                         *(["--force"] if command == "augment" else [])])
            assert result.exit_code == 2, (command, extra, result.output)
            assert "--out" in result.output or "--work" in result.output
    assert _files(dataset) == before
    assert not (tmp_path / "o").exists() and not (tmp_path / "w").exists()


def test_no_output_option_can_overwrite_what_a_command_reads(dataset: Path, tmp_path: Path):
    """tune, dataset and sample refuse an --out over their inputs; validate refuses a --report inside an
    asset it reads (a report over its mobility.urdf), pretrain an --out inside --data; convert --force
    replaces an asset folder, never a plain file."""
    from artiaug.settings import load_settings
    from artiaug.stages.sample import SampleRun

    before = _files(dataset)
    plain = tmp_path / "notes.txt"
    plain.write_text("mine")
    commands = [["tune", str(dataset), "--category", "Test", "--grid", "sync.spread=1,3", "--out", str(dataset)],
                ["dataset", str(dataset), "--categories", "Test", "--out", str(tmp_path)],
                ["validate", str(dataset / "hinge"), "--report", str(dataset / "hinge" / "mobility.urdf")],
                ["pretrain", "--out", str(dataset / "hinge" / "mobility.urdf"), "--data", str(dataset)],
                ["convert", str(dataset / "hinge"), str(plain), "--force", "--collision", "hull"]]
    for args in commands:
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and "Traceback" not in result.output, (args, result.output)
        assert "--out" in result.output or "--report" in result.output or "not an asset folder" in result.output
    with pytest.raises(ExportError, match="--out"):
        SampleRun.open(tmp_path / "work", {"hinge": dataset / "hinge"}, tmp_path / "work", load_settings("Test"))
    assert _files(dataset) == before and plain.read_text() == "mine"


def test_an_output_whose_parent_cannot_be_written_is_one_line(dataset: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch):
    def refused(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(export.tempfile, "mkdtemp", refused)  # as in a folder of another user's
    result = runner.invoke(app, ["convert", str(dataset / "hinge"), str(tmp_path / "out"), "--collision", "hull"])
    assert result.exit_code == 2 and "Permission denied" in result.output, result.output
    assert "writable" in result.output and not (tmp_path / "out").exists()


def test_a_second_run_writing_the_same_output_loses_neither(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    write_hinge(tmp_path / "src")
    sim = make_sim_ready(load_object(tmp_path / "src"), SimReadyConfig())
    out = tmp_path / "out"
    original = export._write_folder

    def while_another_run_finishes(sim, folder, provenance, mjcf):  # the other run renames its folder into place
        original(sim, folder, provenance, mjcf)
        original(sim, out, {"run": "first"}, mjcf)

    monkeypatch.setattr(export, "_write_folder", while_another_run_finishes)
    with pytest.raises(ExportError, match="already exists"):
        write_asset(sim, out)
    assert '"run": "first"' in (out / "meta.json").read_text(), "the first run's output was replaced"
    assert not _staging(tmp_path)


def test_links_that_sanitise_alike_keep_their_own_meshes(tmp_path: Path):
    urdf = (HINGE_URDF.replace('name="lid"', 'name="a b"').replace('link="lid"', 'link="a b"')
            .replace('name="body"', 'name="a_b"').replace('link="body"', 'link="a_b"'))
    write_hinge(tmp_path / "src", urdf)
    asset = load_object(tmp_path / "src")
    out = write_asset(make_sim_ready(asset, SimReadyConfig()), tmp_path / "out")
    back = load_object(out)
    for name in ("a b", "a_b"):
        np.testing.assert_allclose(np.concatenate([v.mesh.vertices for v in back.links[name].visuals]),
                                   np.concatenate([v.mesh.vertices for v in asset.links[name].visuals]), atol=1e-9)
    assert len(set(link_stems(["a b", "a_b", "a.b", "a/b", "A_B", "a_b_1"]).values())) == 6
    assert len({s.lower() for s in link_stems(["Lid", "lid", "LID"]).values()}) == 3


def test_a_killed_runs_staging_folder_is_cleared_by_the_next_write(tmp_path: Path):
    write_hinge(tmp_path / "src")
    sim = make_sim_ready(load_object(tmp_path / "src"), SimReadyConfig())
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.{dead.pid}.abc.tmp"
    live = tmp_path / f".out.{os.getpid()}.abc.tmp"  # a run still writing: left alone
    for folder in (stale, live):
        (folder / "asset").mkdir(parents=True)
    write_asset(sim, tmp_path / "out")
    assert not stale.exists() and live.exists()


def test_sigterm_while_writing_leaves_no_staging_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    write_hinge(tmp_path / "src")
    original = export._write_folder

    def killed_halfway(sim, folder, provenance, mjcf):
        (folder / "textured_objs").mkdir(parents=True)
        os.kill(os.getpid(), signal.SIGTERM)
        original(sim, folder, provenance, mjcf)

    monkeypatch.setattr(export, "_write_folder", killed_halfway)
    result = runner.invoke(app, ["convert", str(tmp_path / "src"), str(tmp_path / "out"), "--collision", "hull"])
    assert result.exit_code == 143, result.output
    assert "SIGTERM" in result.output
    assert not (tmp_path / "out").exists() and not _staging(tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_convert_stops_keeps_its_pieces_and_resumes_to_the_same_asset(tmp_path: Path, sig: int):
    """Interrupted while CoACD works, ``convert`` exits at once with nothing half-written; the rerun takes
    the pieces that finished from the cache and writes what an uninterrupted run writes."""
    assert runner.invoke(app, ["demo-data", str(tmp_path / "ds"), "--category", "Scissors", "--count", "1"]
                         ).exit_code == 0
    obj = tmp_path / "ds" / "scissors_000"
    command = [str(Path(sys.executable).with_name("artiaug")), "convert", str(obj)]
    env = {**os.environ, "ARTIAUG_CACHE": str(tmp_path / "cache")}
    clean = subprocess.run([*command, str(tmp_path / "clean")], env={**env, "ARTIAUG_CACHE": str(tmp_path / "c2")},
                           capture_output=True, text=True)
    assert clean.returncode == 0, clean.stderr
    run = subprocess.Popen([*command, str(tmp_path / "out")], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    # decomposition has begun once the cache folder exists
    _interrupt(run, sig, lambda: (tmp_path / "cache").exists(), "convert")
    assert not (tmp_path / "out").exists() and not _staging(tmp_path)
    again = subprocess.run([*command, str(tmp_path / "out")], env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    compare = filecmp.dircmp(tmp_path / "clean", tmp_path / "out")
    assert not compare.left_only and not compare.right_only
    for sub in ("mobility.urdf", *(f"textured_objs/{f}" for f in os.listdir(tmp_path / "clean" / "textured_objs"))):
        assert (tmp_path / "clean" / sub).read_bytes() == (tmp_path / "out" / sub).read_bytes(), sub


def test_reports_and_artefacts_get_the_users_umask_and_a_truncated_cache_is_a_miss(tmp_path: Path):
    from artiaug.io.pieces import load_npz, read_cached, write_cached
    from artiaug.io.workfolder import write_json
    from artiaug.simready import convex_hull

    old = os.umask(0o022)
    try:
        assert write_json(tmp_path / "r.json", {"a": 1}).stat().st_mode & 0o777 == 0o644
        write_cached("k", [convex_hull(np.vstack([np.eye(3), np.zeros(3)]), 0.0)], root=tmp_path)
    finally:
        os.umask(old)
    cached = tmp_path / "pieces" / "k.npz"
    assert cached.stat().st_mode & 0o777 == 0o644
    assert read_cached("k", root=tmp_path)
    cached.write_bytes(cached.read_bytes()[:40])  # truncated, as by a full disk or a killed copy
    assert read_cached("k", root=tmp_path) is None
    with pytest.raises(ArtiaugError, match="rerun 'artiaug decompose'"):
        load_npz(cached)
    assert not list(tmp_path.rglob("*.tmp"))


def _logged(*args: str) -> subprocess.CompletedProcess:
    """``artiaug ARGS`` with stderr a pipe (a log file, CI), at rich's default width."""
    return subprocess.run([str(Path(sys.executable).with_name("artiaug")), *args], capture_output=True, text=True,
                          env={k: v for k, v in os.environ.items() if k != "COLUMNS"})


def test_an_error_or_a_warning_is_one_line_in_a_log(dataset: Path, tmp_path: Path):
    """stderr that is not a terminal still gets each error and each warning on one line, however long:
    an error of ours, a count option out of range (typer's own check would print a box of usage) and a
    warning logged while converting."""
    for args in (["convert", str(dataset / "hinge"), str(dataset / "hinge" / "x"), "--collision", "hull"],
                 ["convert", str(dataset / "hinge"), str(tmp_path / "y"), "--max-pieces", "0"],
                 ["augment", "--category", "Scissors", "--per-shape", "0", "--out", str(tmp_path / "z")]):
        done = _logged(*args)
        assert done.returncode == 2
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error:"), done.stderr
        assert "--max-pieces" in lines[0] or "--per-shape" in lines[0] or len(lines[0]) > 80
    mimic = write_hinge(tmp_path / "mimic", HINGE_URDF.replace('<child link="lid"/>',
                                                               '<child link="lid"/><mimic joint="fix"/>'))
    done = _logged("convert", str(mimic), str(tmp_path / "out"), "--collision", "hull")
    assert done.returncode == 0, done.stderr
    warned = [line for line in done.stderr.splitlines() if "mimic" in line]
    assert len(warned) == 1 and len(warned[0]) > 80 and warned[0].startswith("WARNING"), done.stderr


def test_a_texture_named_with_a_space_is_kept_under_a_name_without_one(tmp_path: Path):
    src = write_hinge(tmp_path / "src")
    (src / "images" / "tex.png").rename(src / "images" / "my tex.png")
    mtl = src / "textured_objs" / "box.mtl"
    mtl.write_text(mtl.read_text().replace("../images/tex.png", "../images/my tex.png"))
    out = write_asset(make_sim_ready(load_object(src), SimReadyConfig()), tmp_path / "out")
    assert [p.name for p in (out / "images").iterdir()] == ["my_tex.png"]
    back = load_object(out)
    assert any(m.textures for v in back.links["body"].visuals for m in v.mesh.materials)


TINY = "[augment]\nshots = 3\nper_shape = 2\nsheet = 0\n\n[train]\nepochs = 1\nmax_pairs = 16\n"


def test_interrupted_augment_resumes_to_what_an_uninterrupted_run_delivers(tmp_path: Path):
    """Stopped by Ctrl-C once a first sample is delivered, then by SIGTERM once another is, each time
    promptly and leaving no staging folder, augment resumes to the very samples of a run left alone."""
    (tmp_path / "tiny.toml").write_text(TINY)

    def command(root: Path) -> list[str]:
        return [str(Path(sys.executable).with_name("artiaug")), "augment", "--category", "Scissors", "--out",
                str(root / "out"), "--work", str(root / "work"), "--settings", str(tmp_path / "tiny.toml"),
                "--device", "cpu"]

    def samples(root: Path) -> int:
        return len(list((root / "out").glob("*-00[0-9]")))

    env = {**os.environ, "ARTIAUG_CACHE": str(tmp_path / "cache")}
    assert subprocess.run(command(tmp_path / "a"), env=env, capture_output=True).returncode == 0
    for sig in (signal.SIGINT, signal.SIGTERM):  # interrupted while sampling, once one more sample is delivered
        before = samples(tmp_path / "b")
        run = subprocess.Popen(command(tmp_path / "b"), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
        _interrupt(run, sig, lambda before=before: samples(tmp_path / "b") > before, "augment")
        assert not [p for p in (tmp_path / "b").rglob("*.tmp")], "a staging file or folder was left"
    assert subprocess.run(command(tmp_path / "b"), env=env, capture_output=True).returncode == 0

    def delivered(root: Path) -> dict[str, bytes]:
        report = json.loads((root / "out" / "report.json").read_text())
        return {s["name"]: (Path(s["path"]) / "mobility.urdf").read_bytes() for s in report["samples"] if s["passed"]}

    assert delivered(tmp_path / "b") == delivered(tmp_path / "a")


def test_an_output_or_work_folder_under_a_file_is_one_line(dataset: Path, tmp_path: Path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    result = runner.invoke(app, ["convert", str(dataset / "hinge"), str(blocker / "out"), "--collision", "hull"])
    assert result.exit_code == 2 and "error:" in result.output and "Traceback" not in result.output, result.output
    result = runner.invoke(app, ["ingest", str(dataset), "--category", "Box", "--work", str(blocker)])
    assert result.exit_code == 2 and "cannot write" in result.output, result.output
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_decompose_keeps_its_finished_pieces_and_resumes_to_the_same_record(tmp_path: Path, sig: int):
    data = tmp_path / "ds"
    assert runner.invoke(app, ["demo-data", str(data), "--category", "Scissors", "--count", "3"]).exit_code == 0
    artiaug = str(Path(sys.executable).with_name("artiaug"))

    def decompose(work: Path, cache: Path) -> subprocess.Popen:
        env = {**os.environ, "ARTIAUG_CACHE": str(cache)}
        assert subprocess.run([artiaug, "ingest", str(data), "--category", "Scissors", "--work", str(work)],
                              env=env, capture_output=True).returncode == 0
        return subprocess.Popen([artiaug, "decompose", "--work", str(work)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)

    clean = decompose(tmp_path / "clean", tmp_path / "c1")
    assert clean.wait(timeout=600) == 0
    run = decompose(tmp_path / "work", tmp_path / "c2")
    pieces = tmp_path / "c2" / "pieces"
    # interrupted once a first link's pieces are cached
    _interrupt(run, sig, lambda: bool(list(pieces.glob("*.npz"))), "decompose")
    kept = len(list(pieces.glob("*.npz")))
    assert kept >= 1 and not list(tmp_path.rglob("*.tmp"))
    assert decompose(tmp_path / "work", tmp_path / "c2").wait(timeout=600) == 0
    record = json.loads((tmp_path / "work" / "decompose.json").read_text())
    assert sum(link["cached"] for link in record["links"]) >= kept
    assert record["fingerprint"] == json.loads((tmp_path / "clean" / "decompose.json").read_text())["fingerprint"]
    for made in sorted((tmp_path / "clean" / "pieces").glob("*.npz")):
        with np.load(made) as a, np.load(tmp_path / "work" / "pieces" / made.name) as b:
            assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files), made.name


def test_convert_writes_nothing_that_mujoco_cannot_load(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from artiaug.stages import convert as convert_stage

    write_hinge(tmp_path / "src")
    seen: list[Path] = []

    def refuses(urdf: Path):
        seen.append(urdf)
        raise ValueError("Error: mesh volume is too small")

    monkeypatch.setattr(convert_stage, "load_mujoco", refuses)
    with pytest.raises(ExportError, match="does not load in MuJoCo") as caught:
        convert_stage.convert(tmp_path / "src", tmp_path / "out", collision="hull")
    assert caught.value.path == (tmp_path / "out").resolve() and seen and seen[0].name == "mobility.urdf"
    assert not (tmp_path / "out").exists() and not _staging(tmp_path)
    monkeypatch.undo()
    assert convert_stage.convert(tmp_path / "src", tmp_path / "out", collision="hull").is_dir()


# the zip entry the test holds open is closed by the collector after its file, which Python reports
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_an_interrupt_while_an_artefact_is_written_stays_an_interrupt_and_leaves_nothing(tmp_path: Path,
                                                                                      monkeypatch):
    """Ctrl-C inside numpy's write of an .npz leaves a zip entry open, and closing the zip then raises
    a ValueError in its place, a traceback instead of the one line of an interrupt: the interrupt is
    raised again, and neither the artefact nor its temporary file is left."""
    import zipfile

    from artiaug.io.pieces import save_npz

    opened, handles = zipfile.ZipFile.open, []

    def interrupted(self, *args, **kwargs):
        handles.append(opened(self, *args, **kwargs))  # the entry is open for writing, and Ctrl-C arrives
        raise KeyboardInterrupt

    monkeypatch.setattr(zipfile.ZipFile, "open", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_npz(tmp_path / "pieces.npz", a=np.zeros(3))
    assert not list(tmp_path.iterdir())
