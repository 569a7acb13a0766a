"""can_bridge's core: track commands and e-stop -> ``CanBridge``, behind the managed-node
states (configure opens the bus, activate forwards commands, deactivate and cleanup put STOP
on the bus first); no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..control.commands import TrackCommand
from ..params import build
from . import diagnostics as diag
from .clock_watch import ClockWatch
from .node_params import (
    BridgeNodeParams,
)


@dataclass(frozen=True)
class BridgeNodeConfig:
    """Everything can_bridge is configured with."""

    bridge: Any  # can.config.BridgeConfig
    node: BridgeNodeParams


def bridge_groups() -> dict[str, type]:
    """can_bridge's parameter groups: config/can_bridge.yaml's plus ``node``."""
    from ..can.config import BridgeParams, BusParams

    return {"bus": BusParams, "bridge": BridgeParams, "node": BridgeNodeParams}


def bridge_config_from_flat(flat: dict[str, Any]) -> BridgeNodeConfig:
    """Validate can_bridge's flat parameters (ParamError names key and range)."""
    from ..can.config import BridgeConfig

    cfg = BridgeConfig.from_flat({k: v for k, v in flat.items() if not k.startswith("node.")},
                                 "can_bridge")
    return BridgeNodeConfig(cfg, build(BridgeNodeParams, flat, "node"))


class BridgeCore:
    """``CanBridge`` behind the managed-node states unconfigured / inactive / active.

    * ``configure``: build the bridge from the parameters and open the bus (the first tick
      sends STOP with mode NO_COMMAND, or E_STOP while the e-stop is latched); a bus that
      cannot be opened fails the transition;
    * ``activate``: commands are forwarded, the bridge is ticked;
    * ``deactivate``: STOP goes on the bus at once (an accepted STOP command), then ticking and
      forwarding stop; the ECU's own watchdog keeps the tracks off;
    * ``cleanup`` / ``shutdown``: a final STOP frame, the bus is closed.

    The e-stop latch belongs to this core, not to the bridge: it is latched by ``on_e_stop``
    in every state (unconfigured included), survives every transition (cleanup -> configure
    builds the new bridge with the same latch), and only ``on_e_stop_reset`` with the input
    released clears it. A latched track fault survives the transitions the same way: only
    ``on_faults_reset`` (with a configured bridge that sees the tracks agree) clears it.
    Every time here is ``mono_s``, seconds on a monotonic clock, so no
    jump of ROS time can stretch the command watchdog; ``tick`` also takes ROS time to watch
    for jumps of it, which (like ``on_clock_jump``) hold STOP until a command received after
    the jump.
    """

    def __init__(self, config: BridgeNodeConfig, bus_factory: Any = None) -> None:
        from ..can.watchdog import EStopLatch, FaultLatch

        self.config = config
        self.bus_factory = bus_factory
        self.bridge: Any = None
        self.estop = EStopLatch()
        self.track_fault = FaultLatch()
        self.state = "unconfigured"
        self.last_error = ""
        self.clock = ClockWatch(config.node.clock_jump_s)
        self.counters: dict[str, int] = {"ignored_inactive": 0, "rejected_messages": 0,
                                         "e_stop_resets_refused": 0, "clock_jumps": 0,
                                         "fault_resets_refused": 0,
                                         "e_stop_unheard_publishers": 0}
        self.rejected: dict[str, int] = {}

    def set_config(self, config: BridgeNodeConfig) -> None:
        """New parameters; bus.* and bridge.* take effect at the next configure."""
        self.config = config
        self.clock.forward_s = config.node.clock_jump_s

    def configure(self, mono_s: float) -> bool:
        """Build the bridge and open the bus; False (reason in ``last_error``) if the bus
        cannot be opened or building the bridge raises (cantools missing, DBC unreadable,
        ParamError ...): the exception never reaches rclpy, which would swallow it."""
        try:
            from ..can.bridge import CanBridge

            self.bridge = CanBridge(self.config.bridge, bus_factory=self.bus_factory,
                                    estop=self.estop, track_fault=self.track_fault)
            self.bridge.tick(mono_s)
        except Exception as exc:
            broken, self.bridge = self.bridge, None
            if broken is not None:
                try:
                    broken.shutdown(mono_s)
                except Exception:
                    pass
            self.state = "unconfigured"
            self.last_error = f"configure failed: {exc!r}"
            return False
        if not self.bridge.bus.up:
            self.last_error = (f"cannot open CAN bus {self.config.bridge.bus.interface}:"
                               f"{self.config.bridge.bus.channel}: "
                               f"{self.bridge.bus.last_error or 'unknown error'}")
            self.bridge.shutdown(mono_s)
            self.bridge = None
            return False
        self.last_error = ""
        self.state = "inactive"
        return True

    def activate(self, mono_s: float) -> bool:
        if self.bridge is None:
            return False
        self.state = "active"
        self.bridge.tick(mono_s)
        return True

    def deactivate(self, mono_s: float) -> bool:
        if self.bridge is not None:
            self.bridge.set_command(TrackCommand.STOP, mono_s)
        self.state = "inactive" if self.bridge is not None else "unconfigured"
        return True

    def cleanup(self, mono_s: float) -> bool:
        """STOP, a final STOP frame, bus closed (also the exit path: never raises)."""
        bridge, self.bridge = self.bridge, None
        self.state = "unconfigured"
        if bridge is not None:
            try:
                bridge.set_command(TrackCommand.STOP, mono_s)
            finally:
                bridge.shutdown(mono_s)
        return True

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.counters["rejected_messages"] += 1

    def on_command(self, value: object, mono_s: float) -> bool:
        """A track_command value (int from std_msgs/Int8); True if the bridge accepted it."""
        if self.state != "active" or self.bridge is None:
            self.counters["ignored_inactive"] += 1
            return False
        return bool(self.bridge.set_command(value, mono_s))

    def on_e_stop(self, active: bool, mono_s: float) -> None:
        """The e-stop input, in any state: True latches (STOP on the bus at once if open)."""
        if self.bridge is not None:
            self.bridge.set_e_stop(bool(active), mono_s)
        else:
            self.estop.set_input(bool(active), mono_s)

    def on_e_stop_unheard(self, mono_s: float) -> None:
        """An e-stop publisher this node cannot hear (incompatible QoS): latch the e-stop, as
        if it were pressed, since its presses would be lost."""
        self.counters["e_stop_unheard_publishers"] += 1
        self.on_e_stop(True, mono_s)
        self.on_e_stop(False, mono_s)  # latched; the input itself is unknown, not held

    def on_e_stop_reset(self, mono_s: float) -> bool:
        """Clear a latched e-stop (refused while the input is active), in any state."""
        ok = bool(self.bridge.reset_e_stop(mono_s) if self.bridge is not None
                  else self.estop.reset(mono_s))
        if not ok:
            self.counters["e_stop_resets_refused"] += 1
        return ok

    def on_faults_reset(self, mono_s: float) -> bool:
        """Clear a latched track fault (refused while its cause is present, or unconfigured)."""
        ok = self.bridge is not None and bool(self.bridge.reset_faults(mono_s))
        if not ok:
            self.counters["fault_resets_refused"] += 1
        return ok

    def on_clock_jump(self, mono_s: float, ros_s: float | None = None) -> None:
        """ROS time jumped: STOP until a command received after now (commands already queued
        were decided on the old timeline)."""
        if ros_s is not None:
            self.clock.rebase(ros_s, mono_s)
        self.counters["clock_jumps"] += 1
        if self.bridge is not None:
            from ..can.protocol import Mode

            self.bridge.require_fresh_command(mono_s, Mode.WATCHDOG)

    def tick(self, mono_s: float, ros_s: float | None = None) -> int:
        """Tick the bridge (when active); the ECU-reported tracks (TRACKS_UNKNOWN if stale).
        ``ros_s`` (ROS time now) is watched for jumps."""
        from .conversions import TRACKS_UNKNOWN

        if ros_s is not None and self.clock.observe(ros_s, mono_s) is not None:
            self.on_clock_jump(mono_s)
        if self.bridge is None:
            return TRACKS_UNKNOWN
        if self.state == "active":
            self.bridge.tick(mono_s)
        state = self.bridge.tracks_state
        return TRACKS_UNKNOWN if state is None else int(state)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        if self.bridge is None:
            return diag.unconfigured_bridge_status(node_name, self.state, self.last_error,
                                                   self.estop.latched)
        extra = dict(self.counters)
        extra.update({f"node_rejected.{k}": v for k, v in self.rejected.items()})
        return diag.bridge_status(node_name, self.bridge.diagnostics(), self.state, extra)
