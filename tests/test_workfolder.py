"""The work folder's one resume rule: a stage is current only when its record holds the fingerprint of
its inputs and every artefact it names is there, whole."""

from pathlib import Path

import numpy as np

from artiaug.io.workfolder import current, digest, write_json


def test_a_stage_is_current_only_with_its_fingerprint_and_every_artefact(tmp_path: Path):
    record, artefact = tmp_path / "stage.json", tmp_path / "pieces" / "a.npz"
    fingerprint = digest({"threshold": 0.05}, ["a", "b"], 0)
    assert current(record, fingerprint) is None  # never ran
    write_json(record, {"fingerprint": fingerprint, "members": ["a", "b"]})
    assert current(record, fingerprint) == {"fingerprint": fingerprint, "members": ["a", "b"]}
    assert current(record, digest({"threshold": 0.02}, ["a", "b"], 0)) is None  # other settings
    assert current(record, fingerprint, [artefact]) is None  # an artefact is gone
    artefact.parent.mkdir()
    np.savez(artefact, pieces=np.zeros((4, 3)))
    assert current(record, fingerprint, [artefact]) is not None
    artefact.write_bytes(artefact.read_bytes()[:100])  # cut short (a full disk, a killed copy): run again
    assert current(record, fingerprint, [artefact]) is None
    np.savez(artefact, pieces=np.zeros((4, 3)))
    record.write_text("{ broken", encoding="utf-8")
    assert current(record, fingerprint) is None  # a broken record means: run again
    write_json(record, [fingerprint])
    assert current(record, fingerprint) is None  # not a record at all
