"""Parameter schema of ``config/can_bridge.yaml``: the bus, the bridge and the ECU emulator.

The file holds two ROS 2 params sections, ``can_bridge`` (groups ``bus`` and ``bridge``) and
``ecu_emulator`` (groups ``bus`` and ``ecu``). Every value is validated before anything is opened
or sent: a bad key or value raises ParamError naming it, so the bridge never starts with a
half-valid configuration. All times are in seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import can

from ..params import (
    MAX_ACTUATOR_LATENCY_S,
    ParamError,
    build,
    check_known,
    config_dir,
    load_params_file,
    param,
    to_flat,
)

BRIDGE_NODE = "can_bridge"
ECU_NODE = "ecu_emulator"

#: Nominal CAN bit rates (bit/s) a controller can be set to.
STANDARD_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000,
                     1_000_000)

OFF_MACHINE_INTERFACES = ("udp_multicast",)
"""Interfaces that put frames on the network (refused: see ``BusParams.check``)."""

_INTERFACES = tuple(sorted(can.interfaces.VALID_INTERFACES | {"remote"}))


@dataclasses.dataclass(frozen=True)
class BusParams:
    """How to open the python-can bus (``can.Bus(interface=..., channel=..., ...)``)."""

    interface: str = param("socketcan", "python-can interface: socketcan on the harvester, "
                           "virtual in tests and the in-process simulator, remote through "
                           "can_hub between processes on one machine", choices=_INTERFACES)
    channel: str = param("can0", "interface channel, e.g. can0 / vcan0 / a virtual bus name")
    bitrate: int = param(500_000, "nominal bit rate in bit/s (socketcan: set with ip link; "
                         "ignored by virtual)", lo=10_000, hi=1_000_000)
    receive_own_messages: bool = param(False, "also receive the frames this bus sends")
    send_timeout_s: float = param(0.005, "longest a send may block, seconds", lo=0.0, hi=0.1)
    max_consecutive_send_errors: int = param(
        3, "failed sends in a row that count as a bus fault (close + reconnect)", lo=1, hi=1000)
    reconnect_initial_s: float = param(0.1, "first reconnect delay after a bus fault, seconds",
                                       lo=0.001, hi=60.0)
    reconnect_max_s: float = param(5.0, "reconnect back-off ceiling (delay doubles), seconds",
                                   lo=0.001, hi=600.0)

    def check(self) -> None:
        """Cross-field checks: a standard bit rate, a channel, back-off ceiling >= first delay."""
        if self.bitrate not in STANDARD_BITRATES:
            raise ParamError(f"bus.bitrate = {self.bitrate} is not a standard CAN bit rate; "
                             f"expected one of {', '.join(map(str, STANDARD_BITRATES))}")
        if not self.channel.strip():
            raise ParamError("bus.channel = '' must name the interface channel")
        if self.interface in OFF_MACHINE_INTERFACES:
            raise ParamError(f"bus.interface = {self.interface!r} is refused: it sends through "
                             "the LAN interface, so frames leave this machine and another "
                             "simulation on the network hears them; between processes on one "
                             "machine use 'remote' with can_hub (channel "
                             "ws://127.0.0.1:54701/), or 'socketcan' on vcan0")
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ParamError(f"bus.reconnect_max_s = {self.reconnect_max_s} must be >= "
                             f"bus.reconnect_initial_s = {self.reconnect_initial_s}")


@dataclasses.dataclass(frozen=True)
class BridgeParams:
    """Timing and supervision of the bridge core (``CanBridge``)."""

    period_s: float = param(0.04, "cyclic TRACK_CMD period, seconds", lo=0.005, hi=1.0)
    watchdog_periods: int = param(3, "command timeout in periods: no fresh command for "
                                  "watchdog_periods * period_s -> STOP", lo=1, hi=100)
    status_timeout_s: float = param(0.25, "no valid TRACK_STATUS for this long -> status stale, "
                                    "seconds", lo=0.01, hi=10.0)
    mismatch_tolerance_s: float = param(0.2, "commanded and reported tracks may differ this long "
                                        "before a track fault latches STOP (until faults "
                                        "reset), seconds", lo=0.0, hi=10.0)
    require_status: bool = param(True, "DRIVE only while a valid TRACK_STATUS arrived within "
                                 "status_timeout_s (STOP, mode STATUS_LOST, otherwise); false "
                                 "only on a bench without an actuator ECU")
    min_dwell_s: float = param(0.0, "minimum time between two changes of the driven command "
                               "(relay protection; STOP is never delayed), 0 = off, seconds",
                               lo=0.0, hi=10.0)
    max_counter_delta: int = param(1, "largest accepted status alive-counter step (1 = every "
                                   "skipped counter is rejected, then re-synchronised)",
                                   lo=1, hi=14)
    log_throttle_s: float = param(5.0, "at most one log line per problem kind per this many "
                                  "seconds (the rest is counted), seconds", lo=0.0, hi=3600.0)

    @property
    def command_timeout_s(self) -> float:
        """No fresh command for longer than this -> STOP, seconds."""
        return self.watchdog_periods * self.period_s


@dataclasses.dataclass(frozen=True)
class EcuParams:
    """The actuator-ECU emulator: relays, its own watchdog and its status frames."""

    switching_delay_s: float = param(0.0, "relay delay from accepted frame to tracks switched, "
                                     "seconds (0 = ideal; real relays ~0.01-0.02; the "
                                     "simulator's --can virtual sets it to the field's "
                                     "actuator latency, hence the same limit)",
                                     lo=0.0, hi=MAX_ACTUATOR_LATENCY_S)
    watchdog_timeout_s: float = param(0.2, "no valid TRACK_CMD for this long -> both relays "
                                      "open, seconds", lo=0.01, hi=10.0)
    status_period_s: float = param(0.04, "cyclic TRACK_STATUS period, seconds", lo=0.005, hi=1.0)
    status_on_change: bool = param(True, "also send TRACK_STATUS at once when a relay switches")
    max_counter_delta: int = param(1, "largest accepted command alive-counter step (1 = every "
                                   "skipped counter is rejected, then re-synchronised)",
                                   lo=1, hi=14)


@dataclasses.dataclass(frozen=True)
class BridgeConfig:
    """The ``can_bridge`` section: bus + bridge groups."""

    bus: BusParams = dataclasses.field(default_factory=BusParams)
    bridge: BridgeParams = dataclasses.field(default_factory=BridgeParams)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], source: str = "") -> BridgeConfig:
        """Validate flat dotted parameters (``bus.channel``...); ParamError names the key."""
        check_known(flat, {"bus": BusParams, "bridge": BridgeParams}, source)
        return cls(bus=build(BusParams, flat, "bus", source),
                   bridge=build(BridgeParams, flat, "bridge", source))

    def validated(self, source: str = "") -> BridgeConfig:
        """The same configuration after every range and cross-field check (ParamError)."""
        return BridgeConfig.from_flat({**to_flat(self.bus, "bus"),
                                       **to_flat(self.bridge, "bridge")}, source)


@dataclasses.dataclass(frozen=True)
class EcuConfig:
    """The ``ecu_emulator`` section: bus + ecu groups."""

    bus: BusParams = dataclasses.field(
        default_factory=lambda: BusParams(interface="virtual", channel="harvester"))
    ecu: EcuParams = dataclasses.field(default_factory=EcuParams)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], source: str = "") -> EcuConfig:
        """Validate flat dotted parameters (``ecu.switching_delay_s``...)."""
        check_known(flat, {"bus": BusParams, "ecu": EcuParams}, source)
        defaults = cls().bus
        bus_flat = {f"bus.{k}": v for k, v in dataclasses.asdict(defaults).items()}
        bus_flat.update({k: v for k, v in flat.items() if k.startswith("bus.")})
        return cls(bus=build(BusParams, bus_flat, "bus", source),
                   ecu=build(EcuParams, flat, "ecu", source))

    def validated(self, source: str = "") -> EcuConfig:
        """The same configuration after every range and cross-field check (ParamError)."""
        return EcuConfig.from_flat({**to_flat(self.bus, "bus"), **to_flat(self.ecu, "ecu")},
                                   source)


def default_config_path() -> Path:
    """``config/can_bridge.yaml`` of the source tree or the installed share folder."""
    return config_dir() / "can_bridge.yaml"


def load_bridge_config(path: str | Path | None = None) -> BridgeConfig:
    """Read and validate the ``can_bridge`` section of a params file (default: the package's)."""
    path = Path(path) if path is not None else default_config_path()
    return BridgeConfig.from_flat(load_params_file(path, BRIDGE_NODE), str(path))


def load_ecu_config(path: str | Path | None = None) -> EcuConfig:
    """Read and validate the ``ecu_emulator`` section of a params file (default: the package's)."""
    path = Path(path) if path is not None else default_config_path()
    return EcuConfig.from_flat(load_params_file(path, ECU_NODE), str(path))


def bus_kwargs(params: BusParams) -> dict[str, Any]:
    """Keyword arguments for ``can.Bus`` from validated bus parameters."""
    kwargs: dict[str, Any] = {
        "interface": params.interface,
        "channel": params.channel,
        "receive_own_messages": params.receive_own_messages,
    }
    if params.interface not in ("socketcan", "virtual"):
        kwargs["bitrate"] = params.bitrate  # socketcan: set by `ip link`; virtual: no bit timing
    return kwargs
