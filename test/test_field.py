"""Field files: the schema loads, round-trips, and bad files name the file and the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lettuce_harvester.sim.field import FieldError, field_from_dict, load_field, save_field
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario

FIELDS = Path(__file__).resolve().parents[1] / "config" / "fields"


def test_shipped_field_files_equal_their_scenarios() -> None:
    for name in ("paper", "weeds", "hard"):
        f, s = load_field(FIELDS / f"{name}.yaml"), scenario(name)
        assert np.allclose(f.lettuce, s.lettuce, atol=1e-4)
        assert np.allclose(f.weeds, s.weeds, atol=1e-4) and f.conditions == s.conditions


def test_every_scenario_round_trips_through_a_file(tmp_path: Path) -> None:
    for name in SCENARIOS:
        s = scenario(name)
        save_field(s, tmp_path / f"{name}.yaml")
        f = load_field(tmp_path / f"{name}.yaml")
        assert np.array_equal(f.lettuce, s.lettuce) and f.start == s.start
        assert f.conditions == s.conditions


def test_minimal_file_gets_defaults() -> None:
    f = field_from_dict({"lettuce": [[0.0, 1.0], [0.1, 0.5]]})
    assert f.lettuce[0, 1] == 0.5  # sorted along the row
    assert f.start.y == pytest.approx(-1.0) and len(f.weeds) == 0
    assert f.conditions.detection_noise == 0.0


@pytest.mark.parametrize("doc, words", [
    ({}, ["missing 'lettuce'"]),
    ({"lettuce": []}, ["'lettuce' is empty"]),
    ({"lettuce": [[0, "a"]]}, ["'lettuce'", "[x, y]"]),
    ({"lettuce": [[0, 1]], "weeds": [[1]]}, ["'weeds'"]),
    ({"lettuce": [[0, 1]], "start": [0, 0]}, ["'start'", "[x, y, theta]"]),
    ({"lettuce": [[0, 1]], "start": [0, 0, 2.0]}, ["theta", "(-pi/2, pi/2)"]),
    ({"lettuce": [[0, 1]], "conditions": {"detection_noise": -1}},
     ["conditions.detection_noise", "[0.0, 0.5]"]),
    ({"lettuce": [[0, 1]], "conditions": {"slip": [1.0, 0.5]}}, ["conditions.slip"]),
    ({"lettuce": [[0, 1]], "conditions": {"wind": 3}}, ["unknown condition", "wind"]),
    ({"lettuce": [[0, 1]], "rows": 2}, ["unknown key", "rows"]),
])
def test_bad_documents_name_the_key(doc: dict, words: list[str]) -> None:
    with pytest.raises(FieldError) as exc:
        field_from_dict(doc, "row.yaml")
    assert str(exc.value).startswith("row.yaml: ")
    for w in words:
        assert w in str(exc.value)


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(FieldError, match="cannot read field file"):
        load_field(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("lettuce: [[0, 1]\n")
    with pytest.raises(FieldError, match=r"bad\.yaml: not valid YAML"):
        load_field(bad)
