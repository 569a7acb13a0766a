"""CAN logs written by python-can's own writers, for the CAN tests and ``benchmarks/fuzz_can.py``
(python-can must be importable: the callers skip without it)."""

from __future__ import annotations

from pathlib import Path

import can


def write_log(path: Path, msgs: list[can.Message]) -> Path:
    """``msgs`` written to ``path`` by python-can's writer for its suffix (``can.Logger``), or as
    candump text (``(t)  can0  ID   [dlc]  bytes``) for ``.txt``, which python-can does not
    write; returns ``path``."""
    if path.suffix == ".txt":
        path.write_text("".join(
            f"({m.timestamp:.6f})  can0  {m.arbitration_id:03X}   [{m.dlc}]  "
            + " ".join(f"{b:02X}" for b in m.data) + "\n" for m in msgs))
        return path
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    return path
