"""``vessel.file``: your own vessel file, validated like the built-ins (issue 9).

Also: the paper reference's real parameters in the scenario's config (summary.json).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from shiptrack.cli import main
from shiptrack.io.scenario import load_scenario, scenario_from_dict
from shiptrack.io.schema import ScenarioError
from shiptrack.world import vessel_library as lib
from shiptrack.world.reference import Sinusoid

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def _doc_section() -> str:
    text = DOC.read_text()
    start = text.index("## Vessel files")
    return text[start:text.index("\n## ", start + 1)]


def _examples() -> tuple[str, str]:
    """The vessel file and the scenario of docs/scenarios.md's example."""
    ship, scenario = re.findall(r"```toml\n(.*?)```", _doc_section(), flags=re.S)
    return ship, scenario


def _write_example(folder: Path) -> Path:
    ship, scenario = _examples()
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "my_ship.toml").write_text(ship)
    (folder / "my.toml").write_text(scenario)
    return folder / "my.toml"


def test_the_documented_example_loads_with_the_values_it_gives(tmp_path):
    _write_example(tmp_path)
    rec = lib.load_file(tmp_path / "my_ship.toml")
    assert rec.name == "my-workboat" and rec.form == "matrices"
    np.testing.assert_array_equal(rec.M, np.diag([6.0e4, 9.0e4, 2.5e6]))
    np.testing.assert_array_equal(rec.D, np.diag([3.0e3, 1.2e4, 4.0e5]))
    assert rec.hull.draft == 0.5 and rec.wind.lateral_area == 50.0
    np.testing.assert_array_equal(rec.actuators.limit, [1.0e5, 4.0e4, 3.0e5])
    assert rec.assumed == ("dimensions", "wind", "thrust")


def test_every_key_of_the_format_is_documented():
    sec = _doc_section()
    for section, keys in lib.FILE_SECTIONS.items():
        for key in keys if keys is not None else ("M", "D"):
            assert f"`{section}.{key}`" in sec, f"{section}.{key} missing from docs"
    for form in lib.FORMS:
        assert f'"{form}"' in sec


def test_user_files_and_builtins_take_the_same_code_path(tmp_path, monkeypatch):
    calls = []
    real = lib._parse
    monkeypatch.setattr(lib, "_parse", lambda data, where: calls.append(where) or real(data, where))
    _write_example(tmp_path)
    lib.load("cybership2")
    lib.load_file(tmp_path / "my_ship.toml")
    load_scenario(tmp_path / "my.toml")
    assert len(calls) == 3 and calls[0].endswith("cybership2.toml")
    assert calls[1] == calls[2] == str(tmp_path / "my_ship.toml")


@pytest.mark.parametrize("name", lib.available())
def test_each_builtin_file_loads_by_path_as_by_name(name):
    by_name = lib.load(name)
    by_path = lib.load_file(Path(str(lib._vessel_dir() / f"{name}.toml")))
    np.testing.assert_array_equal(by_name.M, by_path.M)
    np.testing.assert_array_equal(by_name.D, by_path.D)
    np.testing.assert_array_equal(by_name.vessel().D, by_path.vessel().D)


def test_a_relative_vessel_file_resolves_against_the_scenario_folder(tmp_path, monkeypatch):
    scenario = _write_example(tmp_path / "cases")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sc = load_scenario(scenario)
    assert sc.vessel.name == "my-workboat"
    assert sc.config["vessel.file"] == str((tmp_path / "cases" / "my_ship.toml").resolve())
    assert sc.config["vessel.preset"] == ""
    assert sc.config["vessel.name"] == "my-workboat"
    np.testing.assert_array_equal(sc.vessel.M, np.diag([6.0e4, 9.0e4, 2.5e6]))


def test_vessel_file_from_set_resolves_against_the_working_directory(tmp_path, monkeypatch):
    _write_example(tmp_path)
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "plain.toml").write_text("[simulation]\nt_final = 1.0\n")
    monkeypatch.chdir(tmp_path)
    sc = load_scenario("cases/plain.toml", ['vessel.file="my_ship.toml"'])
    assert sc.vessel.name == "my-workboat"
    assert Path(sc.config["vessel.file"]).resolve() == (tmp_path / "my_ship.toml").resolve()


def test_vessel_file_and_vessel_preset_together_name_the_key(tmp_path):
    scenario = _write_example(tmp_path)
    text = scenario.read_text().replace("[vessel]\n", '[vessel]\npreset = "cybership2"\n')
    scenario.write_text(text)
    with pytest.raises(ScenarioError, match=r"^vessel\.file: .*vessel\.preset.*not both"):
        load_scenario(scenario)
    # Both given as overrides: the same error.
    with pytest.raises(ScenarioError, match=r"^vessel\.file: .*not both"):
        load_scenario("paper-fig1", [f'vessel.file="{tmp_path / "my_ship.toml"}"',
                                     'vessel.preset="cybership2"'])


def test_vessel_file_override_replaces_a_builtin_preset(tmp_path, capsys):
    """issue 23: --set vessel.file on a built-in (which names a preset) runs that file."""
    _write_example(tmp_path)
    ship = tmp_path / "my_ship.toml"
    sc = load_scenario("paper-fig1", [f'vessel.file="{ship}"'])
    mine = lib.load_file(ship).vessel()
    assert sc.vessel.name == "my-workboat" and sc.config["vessel.preset"] == ""
    np.testing.assert_array_equal(sc.vessel.M, mine.M)
    np.testing.assert_array_equal(sc.vessel.D, mine.D)
    assert sc.vessel.source == lib.load_file(ship).vessel().source
    # ... and vessel.preset as an override replaces a file's vessel.file.
    scenario = _write_example(tmp_path)
    back = load_scenario(scenario, ['vessel.preset="cybership2"'])
    assert back.vessel.name == "cybership2" and back.config["vessel.file"] == ""
    # The command line does the same.
    code = main(["run", "paper-fig1", "--set", f'vessel.file="{ship}"', "--set",
                 "simulation.t_final=0.5", "--no-figures", "--out", str(tmp_path / "o")])
    assert code == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["vessel"]["name"] == "my-workboat"


def test_vessel_m_still_overrides_a_file_vessel(tmp_path):
    scenario = _write_example(tmp_path)
    sc = load_scenario(scenario, ["vessel.m=[7e4, 9e4, 2.5e6]"])
    assert sc.vessel.M[0, 0] == 7e4 and "m overridden" in sc.vessel.name


def test_a_missing_vessel_file_names_the_key(tmp_path):
    (tmp_path / "s.toml").write_text('[vessel]\nfile = "nowhere.toml"\n')
    with pytest.raises(ScenarioError, match=r"^vessel\.file: no vessel file at .*nowhere\.toml"):
        load_scenario(tmp_path / "s.toml")
    with pytest.raises(ScenarioError, match=r"^vessel\.file: no vessel file"):
        scenario_from_dict({"vessel.file": str(tmp_path / "absent.toml")})
    with pytest.raises(ScenarioError, match=r"^vessel\.file: expected a string"):
        scenario_from_dict({"vessel.file": 3})


BAD = [
    ('form = "matrices"', 'form = "guess"', "vessel.form"),
    ("M = [6.0e4, 9.0e4, 2.5e6]", "M = [6.0e4, 9.0e4]", "model.M"),
    ("M = [6.0e4, 9.0e4, 2.5e6]", "M = [6.0e4, -9.0e4, 2.5e6]", "model.M"),
    ("D = [3.0e3, 1.2e4, 4.0e5]", "D = [3.0e3, -1.2e4, 4.0e5]", "nominal.damping"),
    ('damping = "linear"', 'damping = "lin"', "nominal.damping"),
    ('damping = "linear"', 'damping = "operating-point"', "nominal.operating_point"),
    ("[model]", "[modle]", "[modle]"),
    ("draft = 0.5", "drat = 0.5", "dimensions.drat"),
    ("draft = 0.5", "draft = -0.5", "dimensions.draft"),
    ("frontal_area = 15.0", 'frontal_area = "big"', "wind.frontal_area"),
    ("time_constant = [0.5, 0.5, 0.5]", "time_constant = [0.5, -1, 0.5]",
     "thrust.time_constant"),
    ('name = "my-workboat"', "name = 3", "vessel.name"),
    ('M = "kg, kg, kg m^2 (diagonal: surge, sway, yaw)"\n', "", "units.M"),
    ('fields = ["dimensions", "wind", "thrust"]', 'fields = "wind"', "assumed.fields"),
    ("[model]", "[bis]\nmass = 1.0\n[model]", "[bis] is for vessel.form = 'bis'"),
    ("[units]", "[units", "TOML"),
]


@pytest.mark.parametrize(("old", "new", "key"), BAD, ids=[b[2] for b in BAD])
def test_bad_vessel_files_name_the_file_and_the_key(tmp_path, old, new, key):
    scenario = _write_example(tmp_path)
    ship = tmp_path / "my_ship.toml"
    text = ship.read_text()
    assert old in text
    ship.write_text(text.replace(old, new, 1))
    with pytest.raises(lib.LibraryError, match=re.escape(key)) as lib_err:
        lib.load_file(ship)
    assert str(ship) in str(lib_err.value)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(scenario)
    assert exc.value.where == "vessel.file"
    assert str(ship.resolve()) in exc.value.problem and key in exc.value.problem


def test_shiptrack_run_with_a_vessel_file(tmp_path, monkeypatch, capsys):
    _write_example(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "my.toml", "--no-figures", "--out", "out"]) == 0
    out = capsys.readouterr().out
    assert "vessel my-workboat" in out and "ok" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["vessel"]["name"] == "my-workboat"
    assert summary["scenario"]["vessel.file"] == str((tmp_path / "my_ship.toml").resolve())
    assert summary["scenario"]["vessel.preset"] == ""
    assert summary["status"] == "ok"


def test_shiptrack_run_with_a_bad_vessel_file_exits_2_naming_it(tmp_path, monkeypatch, capsys):
    _write_example(tmp_path)
    ship = tmp_path / "my_ship.toml"
    ship.write_text(ship.read_text().replace("draft = 0.5", "draft = -0.5"))
    monkeypatch.chdir(tmp_path)
    assert main(["run", "my.toml", "--no-figures", "--out", "out"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("shiptrack: error: vessel.file: ")
    assert "my_ship.toml" in err and "dimensions.draft" in err
    ship.unlink()
    assert main(["run", "my.toml", "--no-figures", "--out", "out"]) == 2
    assert "vessel.file: no vessel file" in capsys.readouterr().err


def test_the_paper_reference_records_its_real_parameters(tmp_path):
    sc = load_scenario("paper-fig1")
    cfg = sc.config
    assert cfg["reference.type"] == "paper"
    assert cfg["reference.amplitude"] == [10.0, 10.0, 0.5]
    assert cfg["reference.omega"] == [0.3, 0.3, 0.3]
    assert cfg["reference.phase"] == [0.0, math.pi / 2, 0.0]
    assert cfg["reference.offset"] == [0.0, 0.0, 0.0]
    # the recorded numbers rebuild the reference that ran: [10 sin 0.3t, 10 cos 0.3t, 0.5 sin 0.3t]
    rebuilt = Sinusoid(cfg["reference.amplitude"], cfg["reference.omega"],
                       cfg["reference.phase"], cfg["reference.offset"])
    for t in (0.0, 1.3, 7.7):
        expected = [10 * math.sin(0.3 * t), 10 * math.cos(0.3 * t), 0.5 * math.sin(0.3 * t)]
        np.testing.assert_allclose(rebuilt.evaluate(t)[0], expected, atol=1e-12)
        np.testing.assert_allclose(sc.reference.evaluate(t)[0], expected, atol=1e-12)
    assert main(["run", "paper-fig1", "--set", "simulation.t_final=0.5", "--no-figures",
                 "--out", str(tmp_path / "o")]) == 0
    recorded = json.loads((tmp_path / "o" / "summary.json").read_text())["scenario"]
    assert recorded["reference.amplitude"] == [10.0, 10.0, 0.5]
    assert recorded["reference.omega"] == [0.3, 0.3, 0.3]
    assert recorded["reference.phase"] == pytest.approx([0.0, math.pi / 2, 0.0], abs=0)
