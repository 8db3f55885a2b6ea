from pathlib import Path

import numpy as np
import pytest

from artiaug.errors import ArtiaugError
from artiaug.settings import load_settings, pipelines_dir
from artiaug.stages.sync import Reference
from artiaug.synchronize import CodeModel
from artiaug.validate import ValidateConfig
from artiaug.validate.run import _contexts, _Joint


def test_category_file_overrides_defaults_and_command_line_overrides_the_file(tmp_path: Path):
    path = tmp_path / "c.toml"
    path.write_text("[augment]\nshots = 3\n[decompose]\nthreshold = 0.08\n[validate]\nstates = [0.5]\n")
    s = load_settings("Whatever", path, per_shape=7, seed=None)
    assert (s.shots, s.per_shape, s.seed) == (3, 7, 0)
    assert s.decompose.threshold == 0.08 and s.validate.states == (0.5,) and s.source == str(path)


def test_shipped_category_files_load():
    folder = pipelines_dir()
    assert folder is not None
    for path in folder.glob("*.toml"):
        settings = load_settings(path.stem)
        assert settings.source == str(path)
    assert load_settings("Scissors").shots == 4
    assert load_settings("NoSuchCategory").source is None  # defaults


@pytest.mark.parametrize("text, match", [
    ("[augment]\nshotz = 3\n", "unknown setting 'shotz'"),
    ("[decompose]\nthreshold = 'fine'\n", "decompose"),
    ("[physics]\nx = 1\n", "unknown table"),
    ("[augment\n", "not valid TOML"),
    ("[validate]\nstates = [1.5]\n", "fractions"),
    ("[validate]\nothers = 'folded'\n", "limits or rest"),
])
def test_bad_settings_name_the_file_and_the_table(tmp_path: Path, text: str, match: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ArtiaugError, match=match) as info:
        load_settings("Scissors", path)
    assert "bad.toml" in str(info.value) or "states" in str(info.value)


def test_extra_articulation_states_join_the_sweep_contexts():
    a = _Joint("a", 0, 0, -1.0, 1.0, False)
    b = _Joint("b", 1, 1, 0.0, 2.0, False)
    c = _Joint("c", 2, 2, 0.0, 4.0, False)
    plain = dict(_contexts([a, b, c], a, ValidateConfig(), [b, c]))
    extra = dict(_contexts([a, b, c], a, ValidateConfig(states=(0.5,)), [b, c]))
    assert set(plain) < set(extra)
    assert extra["b=0.5"] == {1: 1.0} and extra["others=0.5"] == {1: 1.0, 2: 2.0}
    assert dict(_contexts([a, b, c], a, ValidateConfig(states=(0.5,), others="rest"), [b, c])) == {"rest": {}}
    near = dict(_contexts([a, b, c], a, ValidateConfig(), [c]))  # b is not among a's neighbours
    assert "b=lower" not in near and "c=lower" in near and near["others=lower"] == {1: 0.0, 2: 0.0}


def _reference(limits: np.ndarray) -> Reference:
    """A synchronized reference "a" among members a, b, c with these (3, 1, 2) joint limits."""
    codes = np.eye(3) * np.sqrt(3)
    return Reference("a", ["a", "b", "c"], np.zeros((1, 16, 42, 3)), np.zeros((1, 42, 3)), np.zeros((80, 3), int),
                     np.zeros((1, 3)), np.ones(1), np.zeros((3, 1, 16)), np.zeros((1, 16, 3)), codes,
                     CodeModel(np.ones(1), np.zeros((1, 3)), np.eye(3)[None]), ["j"], limits,
                     np.linalg.lstsq(codes, limits.reshape(3, -1), rcond=None)[0].reshape(3, 1, 2))


def test_synchronized_limits_stay_within_the_members_ranges():
    limits = np.array([[[-0.5, 1.0]], [[0.0, 0.8]], [[-0.4, 0.6]]])  # three members, one joint
    ref = _reference(limits)
    for i in range(3):  # each member's own code gives back its own limits
        assert ref.joint_limits(ref.codes[i])["j"] == pytest.approx(tuple(limits[i, 0]))
    for code in np.random.default_rng(0).normal(scale=5.0, size=(50, 3)):  # far codes stay in range
        lo, hi = ref.joint_limits(code)["j"]
        assert 0.8 - 1e-9 <= hi - lo <= 1.5 + 1e-9 and 0.1 - 1e-9 <= (lo + hi) / 2 <= 0.4 + 1e-9


def test_members_storing_a_part_at_other_rest_angles_leave_the_reference_its_own_range():
    """Bucket handles: one member's handle rests up, another's down, so their numbers are no common range."""
    ref = _reference(np.array([[[-2.64, 0.71]], [[0.0, 4.62]], [[-1.27, 1.27]]]))
    for code in np.random.default_rng(0).normal(size=(10, 3)):
        assert ref.joint_limits(code)["j"] == pytest.approx((-2.64, 0.71))
