"""Parameter schema: ranges are enforced with the range in the message, files match defaults."""

from __future__ import annotations

from pathlib import Path

import pytest

from lettuce_harvester.control.config import ControllerConfig, load_controller_config
from lettuce_harvester.params import ParamError, load_params_file, parse_overrides
from lettuce_harvester.sim.config import SimConfig, load_sim_config

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_shipped_files_equal_the_schema_defaults() -> None:
    """config/mpc.yaml and config/sim_vehicle.yaml cannot drift from the dataclass defaults."""
    assert load_controller_config(CONFIG / "mpc.yaml") == ControllerConfig()
    assert load_sim_config(CONFIG / "sim_vehicle.yaml") == SimConfig()


@pytest.mark.parametrize("item, words", [
    ("mpc.horizon_steps=0", ["mpc.horizon_steps", "[1, 30]"]),
    ("mpc.switch_penalty=-1", ["mpc.switch_penalty", "[0.0, 1000000.0]"]),
    ("mpc.solver=gurobi", ["mpc.solver", "'sphere'"]),
    ("mpc.q=[1.0]", ["mpc.q", "2"]),
    ("vehicle.v_on_mps=.nan", ["vehicle.v_on_mps", "finite"]),
    ("mpc.horizon_steps=2.5", ["mpc.horizon_steps", "integer"]),
    ("mpc.nonsense=1", ["unknown parameter", "mpc.nonsense"]),
    ("mpc.s_f=[0.0, 0.0]", ["mpc.s_f", "singular"]),
    ("mpc.q=[0.0, 0.0]", ["mpc.q", "singular"]),
])
def test_bad_values_are_refused_naming_key_and_range(item: str, words: list[str]) -> None:
    """Every refusal names the key and what was expected."""
    with pytest.raises(ParamError) as exc:
        load_controller_config(CONFIG / "mpc.yaml", overrides=[item])
    for w in words:
        assert w in str(exc.value)


def test_params_file_sections_merge_wildcard_and_node(tmp_path: Path) -> None:
    """'/**' applies to every node and the node's own section wins, as in ROS 2."""
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    mpc: {horizon_steps: 9, switch_penalty: 0.5}\n"
                 "mpc_controller:\n  ros__parameters:\n    mpc: {horizon_steps: 11}\n")
    flat = load_params_file(f, "mpc_controller")
    assert flat == {"mpc.horizon_steps": 11, "mpc.switch_penalty": 0.5}
    assert load_params_file(f, "camera_node") == {"mpc.horizon_steps": 9,
                                                  "mpc.switch_penalty": 0.5}
    g = tmp_path / "q.yaml"
    g.write_text("mpc_controller:\n  ros__parameters:\n    mpc: {horizon_steps: 11}\n")
    with pytest.raises(ParamError, match="no section for node 'camera_node'"):
        load_params_file(g, "camera_node")


def test_unreadable_and_malformed_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match="cannot read"):
        load_params_file(tmp_path / "missing.yaml", "x")
    bad = tmp_path / "bad.yaml"
    bad.write_text("x: [1, 2\n")
    with pytest.raises(ParamError, match=r"bad\.yaml: not valid YAML"):
        load_params_file(bad, "x")


def test_overrides_parse_yaml_values() -> None:
    assert parse_overrides(["a.b=1", "c=[1, 2]", "d=true", "e=sphere"]) == {
        "a.b": 1, "c": [1, 2], "d": True, "e": "sphere"}
    with pytest.raises(ParamError, match="not key=value"):
        parse_overrides(["novalue"])


def test_cross_field_checks() -> None:
    """A window entirely behind the tip, or enumeration over a horizon it cannot enumerate,
    is refused at load."""
    with pytest.raises(ParamError, match=r"mpc.horizon_steps in \[1, 16\]"):
        load_controller_config(CONFIG / "mpc.yaml",
                               overrides=["mpc.solver=enumeration", "mpc.horizon_steps=20"])
    with pytest.raises(ParamError, match="window"):
        load_controller_config(CONFIG / "mpc.yaml",
                               overrides=["window.offset_m=-1.0", "window.length_m=0.5"])


def test_to_params_yaml_round_trips(tmp_path: Path) -> None:
    """A configuration written as a params file loads back identically (tune writes these)."""
    cfg = ControllerConfig().replace({"mpc.switch_penalty": 0.7, "mpc.horizon_steps": 10})
    f = tmp_path / "best.yaml"
    f.write_text(cfg.to_params_yaml())
    assert load_controller_config(f) == cfg
