"""can_bridge: a managed (lifecycle) node between ``track_command`` and the CAN bus.

Life cycle (``rclpy.lifecycle.LifecycleNode``; ``node.autostart`` = true configures and
activates it at start-up, so no lifecycle manager is needed):

* configure: build ``CanBridge`` from ``bus.*`` / ``bridge.*`` and open the bus (the first
  frame is STOP, mode NO_COMMAND); a bus that cannot be opened, or any error while building
  the bridge (cantools missing, DBC unreadable, bad parameters) -> FAILURE (stays
  unconfigured, the reason logged as an error and in diagnostics; rclpy itself would turn an
  exception into a silent ERROR);
* activate: ``track_command`` and the e-stop are forwarded, the timer ticks the bridge
  (receive TRACK_STATUS, watchdog, cyclic TRACK_CMD every ``bridge.period_s``);
* deactivate: STOP goes on the bus at once, then forwarding and ticking stop (the ECU's own
  watchdog keeps the relays open);
* cleanup / shutdown / error: a final STOP frame, the bus is closed. Leaving the process
  (Ctrl-C, ``ros2 lifecycle set ... shutdown``) always ends with STOP on the bus.

Topics: subscribes ``track_command`` (std_msgs/Int8, reliable depth 10), ``e_stop``
(std_msgs/Bool: true latches STOP at once, in every configured state), ``e_stop/reset``
(std_msgs/Empty: clears a latched e-stop once the input is false; driving resumes with the
next fresh command); publishes ``tracks/state`` (std_msgs/Int8: the TrackCommand the ECU
reports its relays are in, -1 while the status is stale) every ``node.state_period_s`` while
active, and ``diagnostics`` (CAN counters, watchdog state, lifecycle state).
``bus.*`` / ``bridge.*`` changes are validated at once and take effect at the next configure;
``node.state_period_s`` applies at once, a new ``node.tick_period_s`` /
``node.diagnostics_period_s`` re-creates its timer at once; ``node.autostart`` is read-only.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Bool, Empty, Int8

from . import conversions as cv
from .bridge_core import BridgeCore, BridgeNodeConfig, bridge_config_from_flat, bridge_groups
from .node_params import BRIDGE_READ_ONLY, ParamTable
from .ros_common import COMMAND_QOS, DEFAULT_QOS, RclpyFactory, now_s, run
from .ros_params import NodeParameters

NODE_NAME = "can_bridge"


class CanBridgeNode(LifecycleNode):
    """The CAN bridge as a managed node; ``bus_factory`` (tests) replaces ``can.Bus``."""

    def __init__(self, bus_factory: Any = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.factory = RclpyFactory()
        self.params = NodeParameters(self, ParamTable(bridge_groups(), bridge_config_from_flat),
                                     self._apply, read_only=BRIDGE_READ_ONLY)
        config = self.params.declare()
        self.core = BridgeCore(config, bus_factory)
        self.state_pub = self.create_publisher(Int8, "tracks/state", COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", DEFAULT_QOS)
        self.create_subscription(Int8, "track_command", self._on_command, COMMAND_QOS)
        self.create_subscription(Bool, "e_stop", self._on_e_stop, COMMAND_QOS)
        self.create_subscription(Empty, "e_stop/reset", self._on_e_stop_reset, COMMAND_QOS)
        self._tick_period_s = config.node.tick_period_s
        self._tick_timer = self.create_timer(self._tick_period_s, self._on_tick)
        self._last_state_s: float | None = None
        self._diag_period_s = config.node.diagnostics_period_s
        self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)

    def _apply(self, config: BridgeNodeConfig) -> None:
        """Post-set: stored (the bridge is rebuilt with ``bus.*`` / ``bridge.*`` at the next
        configure); a new tick or diagnostics period re-creates that timer."""
        self.core.set_config(config)
        if config.node.tick_period_s != self._tick_period_s:
            self.destroy_timer(self._tick_timer)
            self._tick_period_s = config.node.tick_period_s
            self._tick_timer = self.create_timer(self._tick_period_s, self._on_tick)
        if config.node.diagnostics_period_s != self._diag_period_s:
            self.destroy_timer(self._diag_timer)
            self._diag_period_s = config.node.diagnostics_period_s
            self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)

    # -- life cycle ------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        # BridgeCore.configure turns any exception into False with the reason in last_error:
        # an exception escaping here would be swallowed by rclpy (ERROR, nothing logged).
        if not self.core.configure(now_s(self)):
            self.get_logger().error(self.core.last_error)
            return TransitionCallbackReturn.FAILURE
        bus = self.core.config.bridge.bus
        self.get_logger().info(f"CAN bus {bus.interface}:{bus.channel} open, sending STOP")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.core.activate(now_s(self)):
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("active: forwarding track_command to the bus")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.deactivate(now_s(self))
        self.get_logger().info("inactive: STOP sent, no longer forwarding commands")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(now_s(self))
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(now_s(self))
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(now_s(self))
        return TransitionCallbackReturn.SUCCESS

    def stop_on_exit(self) -> None:
        """STOP on the bus and close it (process exit; works after rclpy shut down too)."""
        try:
            t = now_s(self)
        except Exception:
            import time

            t = time.monotonic()
        self.core.cleanup(t)

    # -- inputs ----------------------------------------------------------------------------
    def _on_command(self, msg: Int8) -> None:
        if self.core.state != "active":
            self.core.on_command(int(msg.data), now_s(self))  # ignored, counted
            return
        if not self.core.on_command(int(msg.data), now_s(self)):
            self.get_logger().warning(f"refused track_command {int(msg.data)} (expected 0 STOP, "
                                      "1 LEFT, 2 STRAIGHT, 3 RIGHT)", throttle_duration_sec=5.0)

    def _on_e_stop(self, msg: Bool) -> None:
        if self.core.bridge is None:
            self.core.reject("e_stop_unconfigured")
            return
        self.core.on_e_stop(bool(msg.data), now_s(self))
        if msg.data:
            self.get_logger().warning("e-stop: STOP latched", throttle_duration_sec=1.0)

    def _on_e_stop_reset(self, msg: Empty) -> None:
        if self.core.on_e_stop_reset(now_s(self)):
            self.get_logger().info("e-stop reset: driving resumes with the next command")
        else:
            self.get_logger().warning("e-stop reset refused (input still active or not "
                                      "configured)", throttle_duration_sec=1.0)

    # -- timers ----------------------------------------------------------------------------
    def _on_tick(self) -> None:
        if self.core.state != "active":
            return
        t = now_s(self)
        state = self.core.tick(t)
        period = self.core.config.node.state_period_s
        if self._last_state_s is None or t - self._last_state_s >= period or t < \
                self._last_state_s:
            self._last_state_s = t
            self.state_pub.publish(cv.command_to_int8(self.factory, state))

    def _on_diagnostics(self) -> None:
        status = self.core.diagnostics(self.get_name())
        self.diag_pub.publish(cv.diagnostic_array(self.factory, now_s(self), [status]))


def _label(ret: Any) -> str:
    """A TransitionCallbackReturn as rclpy names it (success / failure / error)."""
    try:
        return str(ret.to_label())
    except Exception:
        return repr(ret)


def _autostart(node: CanBridgeNode) -> None:
    if not node.core.config.node.autostart:
        node.get_logger().info("unconfigured: waiting for lifecycle transitions")
        return
    ret = node.trigger_configure()
    if ret != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error(f"autostart: configure returned {_label(ret)}; staying "
                                f"unconfigured ({node.core.last_error or 'no reason given'})")
        return
    ret = node.trigger_activate()
    if ret != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error(f"autostart: activate returned {_label(ret)}; staying "
                                "inactive")


def main(args: list[str] | None = None) -> None:
    """``ros2 run lettuce_harvester can_bridge [--ros-args --params-file ...]``."""
    run(CanBridgeNode, args, before_spin=_autostart, on_exit=lambda n: n.stop_on_exit())


if __name__ == "__main__":
    main()
