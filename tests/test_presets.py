"""The preset loader names the file and the key of every wrong value."""

import tomllib

import pytest

from foot_contact_physics.core.character import character_settings
from foot_contact_physics.core.contact_cases import load_case
from foot_contact_physics.core.presets import PRESETS_DIR, Field, PresetError, load_preset

SCHEMA = {
    "mu": Field(float, low=0.0, high=2.0),
    "k": Field(int, low=3, high=16),
    "name": Field(str, choices=("a", "b")),
    "enabled": Field(bool, required=False, default=True),
    "bones": Field(dict, item=str, required=False, default={}),
    "solver": {"eps": Field(float, low=0.0), "iterations": Field(int, low=1, required=False, default=50)},
}


def write(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_valid_preset_fills_defaults(tmp_path):
    path = write(tmp_path, 'mu = 1\nk = 4\nname = "a"\n[solver]\neps = 1e-4\n')
    values = load_preset(path, SCHEMA)
    assert values == {
        "mu": 1.0,
        "k": 4,
        "name": "a",
        "enabled": True,
        "bones": {},
        "solver": {"eps": 1e-4, "iterations": 50},
    }
    assert isinstance(values["mu"], float)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('mu = 0.8\nk = 4\nname = "a"\nkk = 3\n[solver]\neps = 1.0\n', ["unknown key 'kk'"]),
        ('mu = "high"\nk = 4\nname = "a"\n[solver]\neps = 1.0\n', ["'mu' must be float"]),
        ('mu = 3.0\nk = 4\nname = "a"\n[solver]\neps = 1.0\n', ["'mu' = 3.0 is out of range"]),
        ('mu = 0.5\nk = true\nname = "a"\n[solver]\neps = 1.0\n', ["'k' must be int"]),
        ('mu = 0.5\nk = 4\nname = "c"\n[solver]\neps = 1.0\n', ["'name' = 'c' is not one of"]),
        ('mu = 0.5\nk = 4\nname = "a"\n[solver]\neps = 1.0\nmax = 2\n', ["unknown key 'solver.max'"]),
        ('mu = 0.5\nk = 4\nname = "a"\n', ["missing key 'solver.eps'"]),
        ('mu = 0.5\nk = 4\nname = "a"\nbones = {x = 1}\n[solver]\neps = 1.0\n', ["'bones.x' must be str"]),
        ("mu = = 1", ["not valid TOML"]),
    ],
)
def test_bad_preset_names_the_key(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(PresetError) as err:
        load_preset(path, SCHEMA)
    message = str(err.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


def test_missing_file(tmp_path):
    with pytest.raises(PresetError, match="not found"):
        load_preset(tmp_path / "none.toml", SCHEMA)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('mu = nan\nk = 4\nname = "a"\n[solver]\neps = 1.0\n', ["'mu' = nan is not a finite number"]),
        ('mu = 0.5\nk = 4\nname = "a"\n[solver]\neps = inf\n', ["'solver.eps' = inf is not a finite number"]),
        ('mu = 0.5\nk = 4\nname = "a"\n[solver]\neps = = 1.0\n', ["line 5", "'eps = = 1.0'"]),
    ],
)
def test_non_finite_numbers_and_syntax_errors_name_the_key(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(PresetError) as err:
        load_preset(path, SCHEMA)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    for word in words:
        assert word in message


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ("mu = 0.8", "mu = 7.0", "'friction.mu' = 7.0 is out of range [0.0, 5.0]"),
        ("mu = 0.8", "mu = -0.1", "'friction.mu' = -0.1 is out of range [0.0, 5.0]"),
        ("mu = 0.8", 'mu = "high"', "'friction.mu' must be float, got str 'high'"),
        ("sides = 4       #", "sidez = 4       #", "unknown key 'friction.sidez'"),
        ("mu = 0.8", "mu = 0.8 0.9", "not valid TOML"),
    ],
)
def test_shipped_case_preset_with_a_bad_value_names_the_file_and_key(tmp_path, old, new, words):
    text = (PRESETS_DIR / "cases" / "case1.toml").read_text()
    assert old in text
    path = tmp_path / "case.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(PresetError) as err:
        load_case(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('total_mass = "heavy"\n', "'total_mass' must be float, got str 'heavy'"),
        ("[foot]\nwidth = 2.0\n", "'foot.width' = 2.0 is out of range [0.01, 0.3]"),
        ("[units]\nscael = 1.0\n", "unknown key 'units.scael'"),
    ],
)
def test_character_settings_over_the_preset_name_the_key(text, words):
    with pytest.raises(PresetError) as err:
        character_settings(tomllib.loads(text))
    assert str(err.value).startswith("character settings: ") and words in str(err.value)
