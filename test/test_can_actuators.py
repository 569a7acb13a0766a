"""CanActuators: the simulator's tracks behind bridge -> virtual bus -> ECU emulator."""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")

import itertools
import random

from lettuce_harvester.can.config import BridgeParams, EcuParams
from lettuce_harvester.can.faults import CanFaults
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.sim.actuators import Actuators, DirectActuators
from lettuce_harvester.sim.can_actuators import CanActuators

DT = 0.04


def _commands(seed: int, n: int, with_stop: bool = True) -> list[TrackCommand]:
    rng = random.Random(seed)
    pool = list(TrackCommand) if with_stop else [TrackCommand.LEFT, TrackCommand.STRAIGHT,
                                                TrackCommand.RIGHT]
    out, cmd = [], TrackCommand.STRAIGHT
    for _ in range(n):
        if rng.random() < 0.35:
            cmd = rng.choice(pool)
        out.append(cmd)
    return out


def _drive(act: Actuators, commands: list[TrackCommand], t0: float = 0.0,
           dt: float = DT) -> list[list[tuple[float, TrackCommand]]]:
    """The simulator's pattern (sim/closed_loop.py): t = k * dt, send, segments(t, t + dt);
    t + dt and (k + 1) * dt differ by ulps, which must not create slivers."""
    out = []
    for k, cmd in enumerate(commands):
        t = t0 + k * dt
        act.send(t, cmd)
        out.append(act.segments(t, t + dt))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identical_to_direct_path_without_faults(seed: int) -> None:
    """No faults, zero relay delay: exactly the segments of DirectActuators(0.0) (same floats),
    for random command sequences at 40 ms steps."""
    commands = _commands(seed, 600)
    can_act = CanActuators()
    assert _drive(can_act, commands) == _drive(DirectActuators(0.0), commands)
    d = can_act.bridge.diagnostics()
    assert d["rx_rejected"] == 0 and can_act.ecu.rejected_total == 0
    assert d["mode_frames.WATCHDOG"] == 0 and d["level"] == 0


def test_relay_delay_equals_direct_path_with_that_latency() -> None:
    """A relay delay d obeys the same commands at the same times as DirectActuators(d), also
    starting at a non-zero time (DirectActuators also splits a span where an unchanged command
    takes effect; the CAN path does not, so the comparison is on the changes)."""
    commands = _commands(7, 300, with_stop=False)
    can_act = CanActuators(ecu_params=EcuParams(switching_delay_s=0.013))
    a = _obeyed_at(_drive(can_act, commands, t0=12.5), 12.5)
    b = _obeyed_at(_drive(DirectActuators(0.013), commands, t0=12.5), 12.5)
    assert [c for _, c in a] == [c for _, c in b] and len(a) > 50
    assert [t for t, _ in a] == pytest.approx([t for t, _ in b], abs=1e-9)


def test_fine_substeps_do_not_change_the_result() -> None:
    """A fixed 5 ms sub-step on top of event stepping gives the same segments."""
    commands = _commands(3, 200)
    a = _drive(CanActuators(max_step_s=0.005), commands)
    assert a == _drive(CanActuators(), commands)


def test_two_instances_do_not_hear_each_other() -> None:
    """Each instance has its own virtual channel."""
    a, b = CanActuators(), CanActuators()
    a.send(0.0, TrackCommand.LEFT)
    b.send(0.0, TrackCommand.RIGHT)
    assert a.segments(0.0, DT) == [(DT, TrackCommand.LEFT)]
    assert b.segments(0.0, DT) == [(DT, TrackCommand.RIGHT)]
    assert a.bridge.foreign_command_frames == 0 and a.channel != b.channel


def _obeyed_at(segments: list[list[tuple[float, TrackCommand]]], t0: float = 0.0
               ) -> list[tuple[float, TrackCommand]]:
    """Flatten to (start time, command) of each change."""
    out: list[tuple[float, TrackCommand]] = []
    t = t0
    for step in segments:
        for dur, cmd in step:
            if not out or out[-1][1] != cmd:
                out.append((t, cmd))
            t += dur
    return out


def test_controller_silence_stops_at_the_bridge_watchdog() -> None:
    """When the controller stops sending (segments still asked for), the tracks stop exactly
    watchdog_periods * period_s after the last command."""
    act = CanActuators()
    act.send(0.0, TrackCommand.STRAIGHT)
    segs = [act.segments(0.0, 0.1), act.segments(0.1, 0.3)]
    assert _obeyed_at(segs) == [(0.0, TrackCommand.STRAIGHT),
                                (pytest.approx(0.12), TrackCommand.STOP)]


@pytest.mark.parametrize("fault", ["bridge_dead", "drop_all"])
def test_dead_bridge_or_cut_wire_stops_at_the_ecu_watchdog(fault: str) -> None:
    """No frames reach the ECU: it opens the relays exactly watchdog_timeout_s after the last
    valid frame, while the controller keeps commanding STRAIGHT."""
    act = CanActuators(ecu_params=EcuParams(watchdog_timeout_s=0.2))
    commands = [TrackCommand.STRAIGHT] * 30
    out = []
    for k, cmd in enumerate(commands):
        if k == 5:
            setattr(act.faults, fault, True)
        act.send(k * DT, cmd)
        out.append(act.segments(k * DT, (k + 1) * DT))
    last_valid = act.ecu.last_valid_s
    assert last_valid is not None and last_valid == pytest.approx(4 * DT, abs=DT + 1e-9)
    assert _obeyed_at(out) == [(0.0, TrackCommand.STRAIGHT),
                               (pytest.approx(last_valid + 0.2), TrackCommand.STOP)]
    assert act.ecu.state.name == "WATCHDOG_STOP"


@pytest.mark.parametrize(("max_delta", "delay_steps"), [(1, 2), (2, 1)])
def test_one_corrupt_frame_delays_the_switch(max_delta: int, delay_steps: int) -> None:
    """A corrupted change frame is refused; the change arrives with the next acceptable frame:
    two periods later with max_counter_delta 1 (the next frame is a skip, refused and
    re-synchronised), one period later with 2."""
    act = CanActuators(ecu_params=EcuParams(max_counter_delta=max_delta))
    commands = [TrackCommand.STRAIGHT] * 5 + [TrackCommand.LEFT] * 10
    out = []
    for k, cmd in enumerate(commands):
        if k == 5:
            act.faults.corrupt_crc_next = 1
        act.send(k * DT, cmd)
        out.append(act.segments(k * DT, (k + 1) * DT))
    changes = _obeyed_at(out)
    assert changes[1] == (pytest.approx((5 + delay_steps) * DT), TrackCommand.LEFT)
    assert act.ecu.rejected["bad_crc"] == 1


def test_bus_off_recovers_after_backoff() -> None:
    """Bus-off on the bridge side: frames stop, the ECU stops the tracks, the bridge reconnects
    after the back-off once the fault clears, and driving resumes with the next command."""
    act = CanActuators(bridge_params=BridgeParams())
    out = []
    for k in range(60):
        if k == 10:
            act.faults.bus_off = True
        if k == 20:
            act.faults.bus_off = False
        act.send(k * DT, TrackCommand.RIGHT)
        out.append(act.segments(k * DT, (k + 1) * DT))
    changes = _obeyed_at(out)
    assert [c for _, c in changes] == [TrackCommand.RIGHT, TrackCommand.STOP, TrackCommand.RIGHT]
    assert 10 * DT < changes[1][0] <= 10 * DT + 0.2 + 1e-9
    assert 20 * DT <= changes[2][0] < 30 * DT
    d = act.bridge.diagnostics()
    assert d["bus.faults"] >= 1 and d["bus.up"] and d["bus.opens"] >= 2


def test_segments_cover_the_span() -> None:
    """Durations always sum to the span, whatever happens on the bus."""
    act = CanActuators(faults=CanFaults(drop_probability=0.3, seed=5))
    for k, cmd in enumerate(_commands(11, 200)):
        act.send(k * DT, cmd)
        segs = act.segments(k * DT, (k + 1) * DT)
        assert sum(d for d, _ in segs) == pytest.approx(DT)
        assert all(d > 0 for d, _ in segs)
    assert act.faults.dropped > 0 and act.ecu.rejected.get("skipped_counter", 0) > 0


def test_min_dwell_spaces_relay_switches() -> None:
    """With min_dwell_s = 0.2 the emulated relays never change twice within 0.2 s, although the
    controller changes its command every step."""
    act = CanActuators(bridge_params=BridgeParams(min_dwell_s=0.2))
    cycle = [TrackCommand.LEFT, TrackCommand.STRAIGHT, TrackCommand.RIGHT]
    _drive(act, [cycle[k % 3] for k in range(100)])
    times = [t for t, _ in act.ecu.transitions]
    assert len(times) >= 15
    assert min(b - a for a, b in itertools.pairwise(times)) >= 0.2 - 1e-9
