"""Launch-time parameter assembly for launch/*.launch.py (no ROS imports: tested here).

Why not just pass the params files to ``launch_ros.actions.Node(parameters=[file])``: a params
file section ``mpc_controller:`` does not apply to ``/<namespace>/mpc_controller`` (rcl matches
fully qualified names; ros2/ros2#569, ros2/rcl#954), so a pushed namespace would silently drop
every tuned value. The launch files therefore read each file's section for the node here
(``params.load_params_file``: ``/**`` + node name), merge files left to right and the launch
arguments last, check every value against the node's schema (a wrong value fails the launch
with the key and range; an integer given for a float parameter is converted, which rclpy's
static typing would otherwise refuse) and hand ``launch_ros`` one flat dict per node.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..params import ParamError, is_ros_standard, load_params_file, specs

EXECUTABLES = {"camera_node": "camera_node", "mpc_controller": "mpc_controller",
               "can_bridge": "can_bridge", "sim_vehicle": "sim_vehicle"}
"""Node name -> console_scripts entry point (setup.py)."""


def node_groups(node_name: str) -> dict[str, type]:
    """The parameter groups (prefix -> dataclass) a node declares."""
    from .bridge_core import bridge_groups
    from .camera_core import camera_groups
    from .mpc_core import mpc_groups
    from .sim_core import sim_groups

    table = {"camera_node": camera_groups, "mpc_controller": mpc_groups,
             "can_bridge": bridge_groups, "sim_vehicle": sim_groups}
    if node_name not in table:
        raise ParamError(f"unknown node {node_name!r}; expected one of {', '.join(table)}")
    return table[node_name]()


def node_parameters(node_name: str, files: Iterable[str | Path],
                    overrides: Mapping[str, Any] | None = None,
                    use_sim_time: bool | None = None) -> dict[str, Any]:
    """One node's parameters as a flat dict for ``launch_ros.actions.Node(parameters=[...])``.

    ``files``: params files, later ones winning; a file without a section for the node is
    skipped. ``overrides``: launch arguments, applied last. Every value is validated and
    coerced to its declared type; keys outside the node's schema raise ParamError.
    """
    known = {s.name: s for prefix, cls in node_groups(node_name).items()
             for s in specs(cls, prefix)}
    flat: dict[str, Any] = {}
    for path in files:
        try:
            flat.update(load_params_file(path, node_name))
        except ParamError as exc:
            if "no section for node" not in str(exc):
                raise
    flat.update(overrides or {})
    out: dict[str, Any] = {}
    for key, value in flat.items():
        if key == "use_sim_time":
            out[key] = bool(value)
            continue
        if is_ros_standard(key):  # every ROS 2 node owns these: passed through to rcl
            out[key] = value
            continue
        if key not in known:
            raise ParamError(f"{node_name}: unknown parameter {key!r}")
        out[key] = known[key].validate(value, node_name)
    if use_sim_time is not None:
        out["use_sim_time"] = bool(use_sim_time)
    return out


def as_bool(text: str) -> bool:
    """A launch argument string -> bool (true/false, 1/0, yes/no)."""
    t = str(text).strip().lower()
    if t in ("true", "1", "yes", "on"):
        return True
    if t in ("false", "0", "no", "off", ""):
        return False
    raise ParamError(f"expected true or false, got {text!r}")


def hub_port(interface: str, channel: str) -> int | None:
    """The port of the can_hub a launch file must start for ``interface`` / ``channel``: the
    ``remote`` interface on a loopback ``ws://`` URL (None otherwise: socketcan, or a hub
    someone else runs elsewhere). Raises ParamError for a remote URL that is not loopback."""
    from urllib.parse import urlsplit

    if interface != "remote":
        return None
    url = urlsplit(channel if "://" in channel else f"ws://{channel}")
    host = url.hostname or ""
    try:
        from ..can.hub import check_loopback

        check_loopback(host)
    except ValueError as exc:
        raise ParamError(f"can_channel = {channel!r}: {exc}") from exc
    return url.port or 54701
