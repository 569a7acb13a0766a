"""Open a python-can bus from parameters, survive its faults, reconnect with back-off.

``BusManager`` never raises out of ``send`` / ``receive``: a send error, a receive error (the
interface vanished), a bus-off error frame or ``bus.state == ERROR`` is counted, the owner's
last-words frame (STOP) is tried once, the bus is closed, and reopening is attempted after a
back-off that doubles from ``reconnect_initial_s`` to ``reconnect_max_s``. All times in seconds
on the caller's clock.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, Protocol

import can

from .config import BusParams, bus_kwargs
from .throttle import ThrottledLog

log = logging.getLogger(__name__)

# linux/can/error.h: error class bits in the id of a socketcan error frame, and data[1] bits.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40


SHUTDOWN_TIMEOUT_S = 1.0
"""Longest wait for a network-backed bus to shut down, seconds."""


def _shutdown_quietly(bus: BusLike) -> None:
    try:
        bus.shutdown()
    except Exception as exc:
        log.debug("bus shutdown failed: %s", exc)
        # a bus whose connection is already gone: do not let BusABC.__del__ try again
        if hasattr(bus, "_is_shutdown"):
            bus._is_shutdown = True


class BusLike(Protocol):
    """What the bridge needs from a bus (``can.BusABC`` satisfies it)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

    def recv(self, timeout: float | None = None) -> can.Message | None: ...

    def shutdown(self) -> None: ...


BusFactory = Callable[[BusParams], BusLike]


def open_bus(params: BusParams) -> BusLike:
    """``can.Bus(...)`` from validated parameters (may raise can.CanError / OSError)."""
    bus: BusLike = can.Bus(**bus_kwargs(params))
    return bus


class BusManager:
    """Owns one bus: opening, sending, receiving, fault detection and reconnection."""

    def __init__(self, params: BusParams, factory: BusFactory | None = None,
                 log_throttle_s: float = 5.0) -> None:
        self.params = params
        self.factory: BusFactory = factory or open_bus
        self.bus: BusLike | None = None
        self.log = ThrottledLog(log, log_throttle_s)
        self.backoff_s = params.reconnect_initial_s
        self.next_attempt_s: float | None = None  # None: open at the first chance
        self.last_error = ""
        self.opened_at_s: float | None = None
        self.error_passive = False
        self._consecutive_send_errors = 0
        self.counters: dict[str, int] = {
            "opens": 0, "open_failures": 0, "faults": 0, "frames_sent": 0, "send_errors": 0,
            "send_while_down": 0, "frames_received": 0, "receive_errors": 0,
            "error_frames": 0, "error_passive_events": 0, "bus_off_events": 0,
        }
        self.fault_reasons: dict[str, int] = {}

    # ------------------------------------------------------------------ state
    @property
    def up(self) -> bool:
        """True while a bus is open."""
        return self.bus is not None

    def deadline_s(self) -> float | None:
        """The next reconnect attempt while down, else None."""
        return None if self.up else self.next_attempt_s

    # ------------------------------------------------------------------ open / close
    def ensure_open(self, now_s: float) -> bool:
        """Open the bus if it is down and the back-off has elapsed; True if it is up."""
        if self.bus is not None:
            return True
        if self.next_attempt_s is not None and now_s < self.next_attempt_s:
            return False
        try:
            self.bus = self.factory(self.params)
        except Exception as exc:
            self.counters["open_failures"] += 1
            self.last_error = f"open {self.params.interface}/{self.params.channel}: {exc}"
            self.next_attempt_s = now_s + self.backoff_s
            self.log.report("bus_open_failed", now_s,
                            f"{self.last_error}; retry in {self.backoff_s:.3g} s")
            self.backoff_s = min(self.backoff_s * 2.0, self.params.reconnect_max_s)
            return False
        self.counters["opens"] += 1
        self.opened_at_s = now_s
        self.next_attempt_s = None
        self._consecutive_send_errors = 0
        self.error_passive = False
        if self.counters["opens"] > 1:
            self.log.report("bus_reopened", now_s,
                            f"{self.params.interface}/{self.params.channel} reopened",
                            logging.INFO)
        return True

    def close(self) -> None:
        """Shut the bus down (errors ignored). A network-backed bus (``remote``) gets at most
        ``SHUTDOWN_TIMEOUT_S``: python-can-remote's shutdown waits for its server to close the
        socket, and a hung server must not hang the bridge's exit."""
        bus, self.bus = self.bus, None
        if bus is None:
            return
        if self.params.interface in ("virtual", "socketcan"):
            _shutdown_quietly(bus)
            return
        worker = threading.Thread(target=_shutdown_quietly, args=(bus,), daemon=True,
                                  name="can-bus-shutdown")
        worker.start()
        worker.join(SHUTDOWN_TIMEOUT_S)
        if worker.is_alive():
            log.warning("bus shutdown did not finish within %s s; left behind",
                        SHUTDOWN_TIMEOUT_S)

    def fault(self, now_s: float, reason: str, last_words: can.Message | None = None) -> None:
        """A bus fault: try ``last_words`` once, close, schedule a reconnect after the back-off."""
        self.counters["faults"] += 1
        self.fault_reasons[reason] = self.fault_reasons.get(reason, 0) + 1
        if self.bus is not None and last_words is not None:
            try:
                self.bus.send(last_words, timeout=self.params.send_timeout_s)
                self.counters["frames_sent"] += 1
            except Exception:
                self.counters["send_errors"] += 1
        self.close()
        self.next_attempt_s = now_s + self.backoff_s
        self.log.report("bus_fault", now_s, f"{reason} ({self.last_error}); reconnect in "
                        f"{self.backoff_s:.3g} s")
        self.backoff_s = min(self.backoff_s * 2.0, self.params.reconnect_max_s)

    def _healthy(self, now_s: float) -> None:
        """Reset the back-off once the bus has worked for reconnect_max_s (no flapping reset)."""
        opened = self.opened_at_s
        if opened is not None and now_s - opened >= self.params.reconnect_max_s:
            self.backoff_s = self.params.reconnect_initial_s

    # ------------------------------------------------------------------ traffic
    def send(self, msg: can.Message, now_s: float,
             last_words: Callable[[], can.Message] | None = None) -> bool:
        """Send one frame; False if the bus is down or the send failed (counted, never raises).

        ``max_consecutive_send_errors`` failures in a row are a bus fault; ``last_words`` then
        builds the frame tried once before closing.
        """
        if self.bus is None:
            self.counters["send_while_down"] += 1
            return False
        try:
            self.bus.send(msg, timeout=self.params.send_timeout_s)
        except Exception as exc:
            self.counters["send_errors"] += 1
            self._consecutive_send_errors += 1
            self.last_error = f"send: {exc}"
            self.log.report("bus_send_error", now_s, self.last_error)
            if self._consecutive_send_errors >= self.params.max_consecutive_send_errors:
                self.fault(now_s, "send_errors", last_words() if last_words else None)
            return False
        self.counters["frames_sent"] += 1
        if self._consecutive_send_errors:
            self._consecutive_send_errors = 0
        self._healthy(now_s)
        return True

    def receive(self, now_s: float, limit: int = 256,
                last_words: Callable[[], can.Message] | None = None) -> list[can.Message]:
        """All data frames waiting (at most ``limit``), without blocking; never raises.

        Error frames are analysed (bus-off -> fault, error-passive -> flagged) and not returned.
        """
        out: list[can.Message] = []
        if self.bus is None:
            return out
        for _ in range(limit):
            try:
                msg = self.bus.recv(timeout=0.0)
            except Exception as exc:
                self.counters["receive_errors"] += 1
                self.last_error = f"receive: {exc}"
                self.fault(now_s, "receive_error", last_words() if last_words else None)
                return out
            if msg is None:
                break
            if msg.is_error_frame:
                self.counters["error_frames"] += 1
                if self._error_frame(msg, now_s):
                    self.fault(now_s, "bus_off", last_words() if last_words else None)
                    return out
                continue
            self.counters["frames_received"] += 1
            out.append(msg)
        self._check_state(now_s, last_words)
        return out

    def _error_frame(self, msg: can.Message, now_s: float) -> bool:
        """Classify a socketcan error frame; True if it reports bus-off."""
        cls = msg.arbitration_id
        data = bytes(msg.data)
        if cls & CAN_ERR_BUSOFF:
            self.counters["bus_off_events"] += 1
            self.last_error = "error frame: bus-off"
            return True
        if cls & CAN_ERR_CRTL and len(data) > 1:
            if data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                if not self.error_passive:
                    self.counters["error_passive_events"] += 1
                self.error_passive = True
                self.log.report("bus_error_passive", now_s, "controller error-passive")
            elif data[1] & CAN_ERR_CRTL_ACTIVE:
                self.error_passive = False
        if cls & CAN_ERR_RESTARTED:
            self.error_passive = False
        return False

    def _check_state(self, now_s: float,
                     last_words: Callable[[], can.Message] | None) -> None:
        bus = self.bus
        if bus is None:
            return
        try:
            state: Any = getattr(bus, "state", can.BusState.ACTIVE)
        except Exception:
            return
        if state == can.BusState.ERROR:
            self.counters["bus_off_events"] += 1
            self.last_error = "bus state ERROR (bus-off)"
            self.fault(now_s, "bus_off", last_words() if last_words else None)
        elif state == can.BusState.PASSIVE:
            if not self.error_passive:
                self.counters["error_passive_events"] += 1
                self.log.report("bus_error_passive", now_s, "bus state PASSIVE")
            self.error_passive = True

    def diagnostics(self) -> dict[str, Any]:
        """Counters and state as a flat dict."""
        out: dict[str, Any] = {f"bus.{k}": v for k, v in self.counters.items()}
        out.update({f"bus.fault.{k}": v for k, v in self.fault_reasons.items()})
        out["bus.up"] = self.up
        out["bus.error_passive"] = self.error_passive
        out["bus.interface"] = self.params.interface
        out["bus.channel"] = self.params.channel
        out["bus.last_error"] = self.last_error
        out["bus.backoff_s"] = self.backoff_s
        return out
