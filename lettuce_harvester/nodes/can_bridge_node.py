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
* cleanup / shutdown / error: a final STOP frame, the bus is closed. ``shutdown`` also ends the
  process (exit 0). Leaving the process on any path (Ctrl-C, SIGTERM, lifecycle shutdown, an
  exception in a callback) ends with STOP on the bus (``ros_common.run``).

Topics: subscribes ``track_command`` (std_msgs/Int8, reliable depth 10), ``e_stop``
(std_msgs/Bool, reliable + transient local depth 1, so a bridge that starts late gets the
button's current state: true latches STOP at once, in every lifecycle state, and the latch
survives every transition; a publisher whose QoS this subscription cannot match latches it
too), ``e_stop/reset`` (std_msgs/Empty: clears a latched e-stop once the input is false;
driving resumes with the next fresh command), ``faults/reset`` (std_msgs/Empty: clears a
latched track fault once the tracks agree with the command again); publishes ``tracks/state``
(std_msgs/Int8: the TrackCommand the ECU reports its relays are in, -1 while the status is
stale) every ``node.state_period_s`` while active, and ``diagnostics`` (CAN counters, watchdog
state, lifecycle state).

Time: the bridge core runs on the monotonic clock (watchdog, status timeout, cyclic frames), so
sim time or a stepped system clock cannot stretch its timeouts; a jump of ROS time (rclpy's
jump callback, or seen between ticks) holds STOP until a command received after the jump.
``bus.*`` / ``bridge.*`` changes are validated at once and take effect at the next configure;
``node.state_period_s`` applies at once, a new ``node.tick_period_s`` /
``node.diagnostics_period_s`` re-creates its timer at once; ``node.autostart`` is read-only.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future
from std_msgs.msg import Bool, Empty, Int8

from . import conversions as cv
from .bridge_core import BridgeCore, BridgeNodeConfig, bridge_config_from_flat, bridge_groups
from .node_params import BRIDGE_READ_ONLY, ParamTable
from .ros_common import (
    COMMAND_QOS,
    DEFAULT_QOS,
    E_STOP_QOS,
    RclpyFactory,
    mono_s,
    now_s,
    run,
    steady_clock,
    watch_clock_jumps,
)
from .ros_params import NodeParameters

AUTOSTART_RETRY_S = 1.0
"""With ``node.autostart``, a failed configure (bus not there yet) is retried this often, s."""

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
        self.finished = Future()  # done after a lifecycle shutdown: the process exits
        self.create_subscription(
            Bool, "e_stop", self._on_e_stop, E_STOP_QOS,
            event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=self._on_e_stop_incompatible))
        self.create_subscription(Empty, "e_stop/reset", self._on_e_stop_reset, COMMAND_QOS)
        self.create_subscription(Empty, "faults/reset", self._on_faults_reset, COMMAND_QOS)
        self._jump_handle = watch_clock_jumps(self, config.node.clock_jump_s,
                                              self._on_clock_jump)
        self._retry_timer: Any = None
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
        if not self.core.configure(mono_s()):
            # autostart retries once a second while the bus is missing: one line per 10 s
            self.get_logger().error(self.core.last_error, throttle_duration_sec=10.0)
            return TransitionCallbackReturn.FAILURE
        bus = self.core.config.bridge.bus
        self.get_logger().info(f"CAN bus {bus.interface}:{bus.channel} open, sending STOP")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.core.activate(mono_s()):
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("active: forwarding track_command to the bus")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.deactivate(mono_s())
        self.get_logger().info("inactive: STOP sent, no longer forwarding commands")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(mono_s())
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(mono_s())
        self.get_logger().info("shutdown: STOP sent, bus closed; exiting")
        if not self.finished.done():
            self.finished.set_result(True)
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.cleanup(mono_s())
        return TransitionCallbackReturn.SUCCESS

    def stop_on_exit(self) -> None:
        """STOP on the bus and close it (process exit; works after rclpy shut down too)."""
        self.core.cleanup(mono_s())

    # -- inputs ----------------------------------------------------------------------------
    def _on_command(self, msg: Int8) -> None:
        if self.core.state != "active":
            self.core.on_command(int(msg.data), mono_s())  # ignored, counted
            return
        if not self.core.on_command(int(msg.data), mono_s()):
            self.get_logger().warning(f"refused track_command {int(msg.data)} (expected 0 STOP, "
                                      "1 LEFT, 2 STRAIGHT, 3 RIGHT)", throttle_duration_sec=5.0)

    def _on_e_stop(self, msg: Bool) -> None:
        self.core.on_e_stop(bool(msg.data), mono_s())
        if msg.data:
            self.get_logger().warning(f"e-stop: STOP latched ({self.core.state})",
                                      throttle_duration_sec=1.0)

    def _on_e_stop_incompatible(self, event: Any) -> None:
        self.core.on_e_stop_unheard(mono_s())
        self.get_logger().error(
            "e_stop has a publisher with an incompatible QoS (it must be reliable + transient "
            "local): its presses cannot be heard, e-stop latched")

    def _on_e_stop_reset(self, msg: Empty) -> None:
        if self.core.on_e_stop_reset(mono_s()):
            self.get_logger().info("e-stop reset: driving resumes with the next command")
        else:
            self.get_logger().warning("e-stop reset refused: the e-stop input is still active",
                                      throttle_duration_sec=1.0)

    def _on_faults_reset(self, msg: Empty) -> None:
        if self.core.on_faults_reset(mono_s()):
            self.get_logger().info("faults reset: driving resumes with the next command")
        else:
            self.get_logger().warning("faults reset refused: the tracks still differ from the "
                                      "command, or the bridge is not configured",
                                      throttle_duration_sec=1.0)

    def _on_clock_jump(self, now: float, mono: float) -> None:
        self.core.on_clock_jump(mono, now)
        self.get_logger().warning(f"ROS time jumped (now {now:.3f} s): STOP until a command "
                                  "received after the jump")

    # -- timers ----------------------------------------------------------------------------
    def _on_tick(self) -> None:
        if self.core.state != "active":
            return
        t = now_s(self)
        jumps = self.core.counters["clock_jumps"]
        state = self.core.tick(mono_s(), t)
        if self.core.counters["clock_jumps"] != jumps:
            self.get_logger().warning("ROS time jumped: STOP until a command received after "
                                      "the jump")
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
    """Configure and activate (``node.autostart``); a configure that fails because the bus is
    not there yet is retried every AUTOSTART_RETRY_S on the steady clock."""
    if not node.core.config.node.autostart:
        node.get_logger().info("unconfigured: waiting for lifecycle transitions")
        return
    if _try_autostart(node):
        return

    def retry() -> None:
        if node.core.state != "unconfigured" or _try_autostart(node):
            node.destroy_timer(node._retry_timer)
            node._retry_timer = None

    node._retry_timer = node.create_timer(AUTOSTART_RETRY_S, retry, clock=steady_clock())


def _try_autostart(node: CanBridgeNode) -> bool:
    """One configure + activate; True when active (or no longer to be retried)."""
    ret = node.trigger_configure()
    if ret != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error(f"autostart: configure returned {_label(ret)}; staying "
                                f"unconfigured ({node.core.last_error or 'no reason given'}), "
                                f"retrying every {AUTOSTART_RETRY_S:g} s",
                                throttle_duration_sec=10.0)
        return False
    ret = node.trigger_activate()
    if ret != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error(f"autostart: activate returned {_label(ret)}; staying "
                                "inactive")
    return True


def main(args: list[str] | None = None) -> None:
    """``ros2 run lettuce_harvester can_bridge [--ros-args --params-file ...]``."""
    run(CanBridgeNode, args, before_spin=_autostart, on_exit=lambda n: n.stop_on_exit())


if __name__ == "__main__":
    main()
