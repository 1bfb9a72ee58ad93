import pytest

from ditree_gym.planners import PresetError, list_presets, load_preset
from ditree_gym.planners.presets import presets_dir


def test_the_presets_folder_ships(tmp_path):
    assert (presets_dir() / "README.md").is_file()
    assert all(isinstance(n, str) for n in list_presets())


def test_load_a_preset(tmp_path):
    (tmp_path / "baseline.toml").write_text('agent = "baseline"\ndescription = "d"\n[params]\nseed = 42\ndgb = 0.85\n')
    assert list_presets(tmp_path) == ["baseline"]
    assert load_preset("baseline", tmp_path) == {"agent": "baseline", "description": "d", "params": {"seed": 42, "dgb": 0.85}}


@pytest.mark.parametrize(
    "text, message",
    [
        ('agent = "baseline"\n[params\n', "not valid TOML"),
        ('agent = "other"\n[params]\n', "must be 'baseline'"),
        ('agent = "baseline"\n', "missing the \\[params\\]"),
        ('agent = "baseline"\nseed = 1\n[params]\n', "unknown top-level keys \\['seed'\\]"),
    ],
)
def test_bad_presets(tmp_path, text, message):
    (tmp_path / "baseline.toml").write_text(text)
    with pytest.raises(PresetError, match=message):
        load_preset("baseline", tmp_path)


def test_unknown_preset_lists_the_known(tmp_path):
    (tmp_path / "factorial.toml").write_text('agent = "factorial"\n[params]\n')
    with pytest.raises(PresetError, match="known: factorial"):
        load_preset("baseline", tmp_path)
