"""The preset loader names the file and the key of every wrong value."""

import tomllib
from dataclasses import replace

import pytest

from foot_contact_physics.core.character import character_settings
from foot_contact_physics.core.contact_cases import load_case
from foot_contact_physics.core.footstep_planner import load_planner_settings
from foot_contact_physics.core.presets import PRESETS_DIR, Field, PresetError, load_preset
from foot_contact_physics.core.simulate import load_simulation_settings
from foot_contact_physics.core.tracking_qp import load_qp_settings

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
    assert_one_line_error(path, path, words)


def assert_one_line_error(path, at, words):
    """Loading `path` fails with one line that starts with the file `at` and holds every word."""
    with pytest.raises(PresetError) as err:
        load_preset(path, SCHEMA)
    message = str(err.value)
    assert message.startswith(f"{at}: ") and "\n" not in message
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


BASE = (
    'mu = 0.5\nk = 4\nname = "a"\nbones = {hip = "Hips", knee = "Knee"}\n'
    + "[solver]\neps = 1e-4\niterations = 20\n"
)


def test_a_preset_based_on_another_holds_only_what_differs(tmp_path):
    """`based_on` lays a file's keys over another's: nested tables key by key, in a chain, by name
    (beside the file) or by a .toml path relative to its folder."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mid.toml").write_text('based_on = "../base.toml"\nk = 6\n[solver]\neps = 1e-3\n')
    (tmp_path / "sub" / "top.toml").write_text('based_on = "mid"\nbones = {knee = "Shin"}\n')
    values = load_preset(tmp_path / "sub" / "top.toml", SCHEMA)
    assert values == {
        "mu": 0.5,
        "k": 6,
        "name": "a",
        "enabled": True,
        "bones": {"hip": "Hips", "knee": "Shin"},
        "solver": {"eps": 1e-3, "iterations": 20},
    }
    assert load_preset(tmp_path / "base.toml", SCHEMA)["solver"] == {"eps": 1e-4, "iterations": 20}


@pytest.mark.parametrize(
    ("files", "at", "words"),
    [
        (
            {"p.toml": 'based_on = "q"\n', "q.toml": 'based_on = "p.toml"\n'},
            "q.toml",
            ["leads back to", "a loop of presets"],
        ),
        ({"p.toml": 'based_on = "p"\n'}, "p.toml", ["leads back to"]),
        (
            {"p.toml": 'based_on = "nowhere"\n'},
            "p.toml",
            ["'based_on' = 'nowhere': no such preset", "nowhere.toml"],
        ),
        ({"p.toml": 'based_on = "gone.toml"\n'}, "p.toml", ["'based_on' = 'gone.toml': no such preset"]),
        ({"p.toml": "based_on = 3\n"}, "p.toml", ["'based_on' must be a preset name or a .toml file, got 3"]),
        ({"p.toml": 'based_on = "base"\nkk = 1\n', "base.toml": BASE}, "p.toml", ["unknown key 'kk'"]),
        (
            {"p.toml": 'based_on = "base"\n[solver]\neps = -1.0\n', "base.toml": BASE},
            "p.toml",
            ["'solver.eps' = -1.0"],
        ),
    ],
)
def test_a_bad_based_on_names_the_file(tmp_path, files, at, words):
    """The message names the file at fault: the one that closes a loop, or the one with the bad key."""
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    assert_one_line_error(tmp_path / "p.toml", tmp_path / at, words)


def test_shipped_presets_based_on_the_default_differ_only_where_they_say(tmp_path):
    """female.toml is the default character but for its mass, table and stature; the paper QP is
    the default without its two balance weights and solved by OSQP, the osqp QP the default solved
    by OSQP, the angular_path QP the default with the angular momentum in its path (its simulation
    re-syncs on the mocap's velocity), the paper planner without its sideways capture steps and
    with the 5 cm dead band, and the paper simulation names both (and blends re-syncs over 0.1 s).
    A user's file anywhere finds a shipped preset by name."""
    female, default = character_settings(path=PRESETS_DIR / "character" / "female.toml"), character_settings()
    assert (female["total_mass"], female["sex"], female["units"]["typical_stature"]) == (62.0, "female", 1.65)
    assert female == default | {
        "total_mass": 62.0,
        "sex": "female",
        "units": default["units"] | {"typical_stature": 1.65},
    }
    paper, plain = load_qp_settings("paper"), load_qp_settings()
    assert paper.centroidal == plain.centroidal | {"com_weight": 0.0, "angular_weight": 0.0}
    assert paper.slip_weight == 0.0 and plain.slip_weight > 0.0  # the paper's objective has no slip rows
    assert paper.spin_yaw_share == 1.0 and plain.spin_yaw_share < 1.0  # nor lighter yaw rows for spins
    osqp = load_qp_settings("osqp")
    same = {
        "centroidal": plain.centroidal,
        "slip_weight": plain.slip_weight,
        "spin_yaw_share": plain.spin_yaw_share,
    }
    assert replace(paper, **same) == osqp
    assert osqp == replace(plain, solver=replace(plain.solver, backend="osqp"))
    assert (plain.solver.backend, paper.solver.backend) == ("daqp", "osqp")
    assert (plain.centroidal["com_weight"], plain.centroidal["angular_weight"]) == (30.0, 300.0)
    assert load_qp_settings("angular_path").centroidal == plain.centroidal | {"support_angular": 1.0}
    assert replace(load_qp_settings("angular_path"), centroidal=plain.centroidal) == plain
    assert plain.centroidal["support_angular"] == 0.0
    simulation = load_simulation_settings("paper")
    assert simulation == load_simulation_settings() | {"qp": "paper", "planner": "paper", "resync_blend": 0.1}
    assert load_simulation_settings("angular_path") == load_simulation_settings() | {
        "qp": "angular_path",
        "resync_on_path": False,
    }
    planner = load_planner_settings("default")
    assert (planner["capture_lateral"], planner["step_deadband"]) == (1.0, 0.1)
    assert load_planner_settings("paper") == planner | {"capture_lateral": 0.0, "step_deadband": 0.05}
    mine = tmp_path / "mine.toml"
    mine.write_text('based_on = "paper"\n[centroidal]\ncom_kp = 80.0\n')
    assert load_qp_settings(mine).centroidal == paper.centroidal | {"com_kp": 80.0}
