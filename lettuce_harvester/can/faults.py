"""Fault injection between a sender and its bus, for tests and the simulator.

``FaultInjectingBus`` wraps any bus and misbehaves as ``CanFaults`` says: drop frames, corrupt
their CRC, cut them short, raise send errors, report bus-off. Counts are "the next n frames" so
tests stay deterministic; ``drop_probability`` uses its own seeded generator.
"""

from __future__ import annotations

import dataclasses
import random

import can

from .bus import BusLike


@dataclasses.dataclass
class CanFaults:
    """What to do to the next frames sent through a ``FaultInjectingBus`` (mutable, live)."""

    drop_next: int = 0  # silently lose the next n frames
    drop_all: bool = False  # lose every frame (a cut wire on the sender's side)
    drop_probability: float = 0.0  # lose each frame with this probability (seeded)
    corrupt_crc_next: int = 0  # flip the CRC byte of the next n frames
    truncate_next: int = 0  # send the next n frames one byte short (wrong DLC)
    send_errors_next: int = 0  # the next n sends raise can.CanOperationError
    bus_off: bool = False  # every send/recv raises and ``state`` is ERROR
    bridge_dead: bool = False  # read by CanActuators: the bridge is no longer stepped
    seed: int = 0
    dropped: int = 0  # frames lost so far (output)
    corrupted: int = 0  # frames altered so far (output)
    _rng: random.Random = dataclasses.field(default_factory=random.Random, repr=False)

    def __post_init__(self) -> None:
        self._rng.seed(self.seed)


class FaultInjectingBus:
    """A bus wrapper applying ``CanFaults`` to sent frames (received frames pass unchanged)."""

    def __init__(self, inner: BusLike, faults: CanFaults) -> None:
        self.inner = inner
        self.faults = faults

    @property
    def state(self) -> can.BusState:
        """ERROR while ``bus_off`` is set, else the inner bus's state."""
        if self.faults.bus_off:
            return can.BusState.ERROR
        return getattr(self.inner, "state", can.BusState.ACTIVE)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` through the faults."""
        f = self.faults
        if f.bus_off:
            raise can.CanOperationError("injected: bus-off")
        if f.send_errors_next > 0:
            f.send_errors_next -= 1
            raise can.CanOperationError("injected: send error")
        if f.drop_all or f.drop_next > 0 or (
                f.drop_probability > 0.0 and f._rng.random() < f.drop_probability):
            f.drop_next = max(0, f.drop_next - 1)
            f.dropped += 1
            return
        data = bytearray(msg.data)
        if f.corrupt_crc_next > 0 and data:
            f.corrupt_crc_next -= 1
            data[0] ^= 0xFF
            f.corrupted += 1
        elif f.truncate_next > 0 and data:
            f.truncate_next -= 1
            data = data[:-1]
            f.corrupted += 1
        else:
            self.inner.send(msg, timeout)
            return
        self.inner.send(can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                                    is_extended_id=msg.is_extended_id), timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Receive from the inner bus (raises while ``bus_off``)."""
        if self.faults.bus_off:
            raise can.CanOperationError("injected: bus-off")
        return self.inner.recv(timeout)

    def shutdown(self) -> None:
        """Shut the inner bus down."""
        self.inner.shutdown()
