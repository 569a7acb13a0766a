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
      sends STOP with mode NO_COMMAND); a bus that cannot be opened fails the transition;
    * ``activate``: commands and e-stop are forwarded, the bridge is ticked;
    * ``deactivate``: STOP goes on the bus at once (an accepted STOP command), then ticking and
      forwarding stop; the ECU's own watchdog keeps the tracks off;
    * ``cleanup`` / ``shutdown``: a final STOP frame, the bus is closed.

    The e-stop is forwarded in every state where a bridge exists (it only ever stops).
    """

    def __init__(self, config: BridgeNodeConfig, bus_factory: Any = None) -> None:
        self.config = config
        self.bus_factory = bus_factory
        self.bridge: Any = None
        self.state = "unconfigured"
        self.last_error = ""
        self.counters: dict[str, int] = {"ignored_inactive": 0, "rejected_messages": 0,
                                         "e_stop_resets_refused": 0}
        self.rejected: dict[str, int] = {}

    def set_config(self, config: BridgeNodeConfig) -> None:
        """New parameters; bus.* and bridge.* take effect at the next configure."""
        self.config = config

    def configure(self, now_s: float) -> bool:
        """Build the bridge and open the bus; False (reason in ``last_error``) if the bus
        cannot be opened or building the bridge raises (cantools missing, DBC unreadable,
        ParamError ...): the exception never reaches rclpy, which would swallow it."""
        try:
            from ..can.bridge import CanBridge

            self.bridge = CanBridge(self.config.bridge, bus_factory=self.bus_factory)
            self.bridge.tick(now_s)
        except Exception as exc:
            broken, self.bridge = self.bridge, None
            if broken is not None:
                try:
                    broken.shutdown(now_s)
                except Exception:
                    pass
            self.state = "unconfigured"
            self.last_error = f"configure failed: {exc!r}"
            return False
        if not self.bridge.bus.up:
            self.last_error = (f"cannot open CAN bus {self.config.bridge.bus.interface}:"
                               f"{self.config.bridge.bus.channel}: "
                               f"{self.bridge.bus.last_error or 'unknown error'}")
            self.bridge.shutdown(now_s)
            self.bridge = None
            return False
        self.last_error = ""
        self.state = "inactive"
        return True

    def activate(self, now_s: float) -> bool:
        if self.bridge is None:
            return False
        self.state = "active"
        self.bridge.tick(now_s)
        return True

    def deactivate(self, now_s: float) -> bool:
        if self.bridge is not None:
            self.bridge.set_command(TrackCommand.STOP, now_s)
        self.state = "inactive" if self.bridge is not None else "unconfigured"
        return True

    def cleanup(self, now_s: float) -> bool:
        if self.bridge is not None:
            self.bridge.set_command(TrackCommand.STOP, now_s)
            self.bridge.shutdown(now_s)
        self.bridge = None
        self.state = "unconfigured"
        return True

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.counters["rejected_messages"] += 1

    def on_command(self, value: object, now_s: float) -> bool:
        """A track_command value (int from std_msgs/Int8); True if the bridge accepted it."""
        if self.state != "active" or self.bridge is None:
            self.counters["ignored_inactive"] += 1
            return False
        return bool(self.bridge.set_command(value, now_s))

    def on_e_stop(self, active: bool, now_s: float) -> None:
        if self.bridge is not None:
            self.bridge.set_e_stop(bool(active), now_s)

    def on_e_stop_reset(self, now_s: float) -> bool:
        if self.bridge is None:
            return False
        ok = bool(self.bridge.reset_e_stop(now_s))
        if not ok:
            self.counters["e_stop_resets_refused"] += 1
        return ok

    def tick(self, now_s: float) -> int:
        """Tick the bridge (when active); the ECU-reported tracks (TRACKS_UNKNOWN if stale)."""
        from .conversions import TRACKS_UNKNOWN

        if self.bridge is None:
            return TRACKS_UNKNOWN
        if self.state == "active":
            self.bridge.tick(now_s)
        state = self.bridge.tracks_state
        return TRACKS_UNKNOWN if state is None else int(state)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        if self.bridge is None:
            return diag.unconfigured_bridge_status(node_name, self.state, self.last_error)
        extra = dict(self.counters)
        extra.update({f"node_rejected.{k}": v for k, v in self.rejected.items()})
        return diag.bridge_status(node_name, self.bridge.diagnostics(), self.state, extra)


