"""Issue 12, runs and their outputs: a run that did not do what was asked is never reported as
complete, the CLI says so with a non-zero exit, bad input exits 2 before anything runs, and no
output is silently overwritten."""

from __future__ import annotations

import json
import math

import pytest

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.field import Field
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import paper
from lettuce_harvester.tools.cli import main


def _short(start: Pose | None = None, n: int = 3) -> Field:
    f = paper()
    return Field(lettuce=f.lettuce[:n], start=start or f.start, name="short")


# ------------------------------------------------------------------ item 1: complete runs


def test_unconfirmed_heads_end_of_row_is_not_complete(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    """``--set tracking.confirm_hits=1000``: no head is ever confirmed, the controller stops
    at 'end of row' with 4 of 10 heads reached: complete false, reason heads_unreached, exit 1
    and a message on stderr."""
    assert main(["simulate", "--set", "tracking.confirm_hits=1000", "--json"]) == 1
    cap = capsys.readouterr()
    m = json.loads(cap.out)
    assert m["complete"] is False and m["reason"] == "heads_unreached"
    assert m["end_reason"] == "end_of_row" and m["heads_reached"] < m["heads"]
    assert "did not complete: heads_unreached" in cap.err and "of 10 heads" in cap.err


def test_start_past_every_head_is_not_complete() -> None:
    """A start past all heads (and past the row's end) gives 0 steps: no_steps; a start past
    the heads but before the row's end drives blind to 'end of row': heads_unreached."""
    f = paper()
    y_last = float(f.lettuce[:, 1].max())
    cfg = load_controller_config()
    res = simulate(Field(lettuce=f.lettuce, start=Pose(f.start.x, y_last + 5.0, 0.0)), cfg)
    assert res.log.steps == 0
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "no_steps")
    d_h = SimConfig().vehicle.harvest_offset_m
    res = simulate(Field(lettuce=f.lettuce, start=Pose(f.start.x, y_last - d_h + 0.1, 0.0)),
                   cfg)
    assert res.metrics["heads_reached"] == 0
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "heads_unreached")


def test_controller_stop_on_invalid_pose_is_not_complete() -> None:
    """A pose the controller refuses (theta beyond +-90 deg) makes it STOP at once: that is
    ``stopped:invalid_pose``, not a finished row."""
    res = simulate(_short(Pose(0.3, -1.35, 0.6 * math.pi)), load_controller_config())
    assert res.log.end_reason == "invalid_pose"
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "stopped:invalid_pose")


def test_harvested_row_is_complete() -> None:
    """The README quick start harvests every head: complete, no reason, exit 0."""
    res = simulate(_short(), load_controller_config(), SimConfig())
    assert res.metrics["complete"] is True and res.metrics["reason"] == ""
    assert res.metrics["heads_reached"] == 3
    assert main(["simulate", "--scenario", "paper"]) == 0


def test_compare_with_an_unharvested_row_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    """compare says which controllers did not complete and exits 1."""
    assert main(["compare", "--set", "tracking.confirm_hits=1000", "--json"]) == 1
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert all(not m["complete"] and m["reason"] == "heads_unreached" for m in doc.values())
    assert "mpc: run did not complete" in cap.err


# ------------------------------------------------------ item 8: compare names what it ran


@pytest.mark.parametrize("key", ["mpc.policy=onoff", "mpc.solver=neighbourhood",
                                 " mpc.switch_penalty = 0.3"])
def test_compare_refuses_overriding_what_it_sets_itself(
        key: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``compare --set mpc.policy=onoff`` would print four rows named after four controllers
    that all ran the same on-off law: refused (exit 2) before any run, naming the key."""
    assert main(["compare", "--set", key, "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and key.partition("=")[0].strip() in cap.err
    assert "compare sets this itself" in cap.err
