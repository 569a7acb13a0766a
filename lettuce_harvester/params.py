"""Parameters: one schema, one validator, shared by the ROS nodes and the CLI.

Every parameter group is a frozen dataclass whose fields carry their range and description
(``param(...)``). The files in ``config/*.yaml`` are ROS 2 params files::

    mpc_controller:
      ros__parameters:
        mpc:
          horizon_steps: 13

so ``ros2 run ... --ros-args --params-file config/mpc.yaml`` and ``lettuce-harvester simulate
--params config/mpc.yaml`` read the same file. Nested keys flatten to dotted ROS parameter names
(``mpc.horizon_steps``). A value outside its range is refused with the range in the message.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

Scalar = bool | int | float | str


class ParamError(ValueError):
    """A parameter or parameter file is invalid; the message names the file, key and range."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """What a parameter may hold: its type, range (inclusive), choices and meaning."""

    name: str
    kind: type
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None  # for list parameters: exact length, None = any
    item_kind: type | None = None  # for list parameters: element type

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is list:
            parts = [f"a list of {'' if self.length is None else str(self.length) + ' '}"
                     f"{self.item_kind.__name__ if self.item_kind else 'value'}s"]
            if self.lo is not None or self.hi is not None:
                parts.append(f"each in [{self.lo}, {self.hi}]")
            return " ".join(parts)
        if self.lo is not None or self.hi is not None:
            return f"in [{self.lo}, {self.hi}]"
        return f"a {self.kind.__name__}"

    def validate(self, value: Any, source: str = "") -> Any:
        """Return ``value`` coerced to this parameter's type, or raise ParamError."""
        where = f"{source}: " if source else ""

        def fail(why: str) -> ParamError:
            return ParamError(
                f"{where}{self.name} = {value!r} {why}; expected {self.range_text()} "
                f"({self.description})"
            )

        if self.kind is list:
            if not isinstance(value, (list, tuple)):
                raise fail("is not a list")
            if self.length is not None and len(value) != self.length:
                raise fail(f"has {len(value)} elements")
            item = ParamSpec(self.name, self.item_kind or float, None, self.description,
                             self.lo, self.hi)
            return [item.validate(v, source) for v in value]
        if self.kind is bool:
            if not isinstance(value, bool):
                raise fail("is not a bool")
            return value
        if self.kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise fail("is not an integer")
        elif self.kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise fail("is not a number")
            value = float(value)
            if not math.isfinite(value):
                raise fail("is not finite")
        elif self.kind is str:
            if not isinstance(value, str):
                raise fail("is not a string")
            if self.choices is not None and value not in self.choices:
                raise fail("is not allowed")
            return value
        if self.lo is not None and value < self.lo:
            raise fail("is out of range")
        if self.hi is not None and value > self.hi:
            raise fail("is out of range")
        return value


def param(
    default: Any,
    description: str,
    lo: float | None = None,
    hi: float | None = None,
    choices: Iterable[str] | None = None,
    length: int | None = None,
) -> Any:
    """A dataclass field carrying its range and description (units belong in the text)."""
    meta = {
        "description": description,
        "lo": lo,
        "hi": hi,
        "choices": tuple(choices) if choices is not None else None,
        "length": length,
    }
    if isinstance(default, list):
        frozen = tuple(default)
        return dataclasses.field(default_factory=lambda: list(frozen), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_KINDS = {"float": float, "int": int, "bool": bool, "str": str}


def _kind_of(annotation: Any) -> tuple[type, type | None]:
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    text = str(text).replace(" ", "")
    if text.startswith("list["):
        return list, _KINDS[text[5:-1]]
    return _KINDS[text], None


def specs(cls: type, prefix: str = "") -> list[ParamSpec]:
    """The ParamSpecs of a parameter dataclass, names prefixed with ``prefix.``."""
    out = []
    for f in dataclasses.fields(cls):
        if "description" not in f.metadata:
            continue
        kind, item = _kind_of(f.type)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        m = f.metadata
        out.append(ParamSpec(
            name=f"{prefix}.{f.name}" if prefix else f.name,
            kind=kind, default=default, description=m["description"],
            lo=m["lo"], hi=m["hi"], choices=m["choices"], length=m["length"], item_kind=item,
        ))
    return out


def build(cls: type[T], flat: Mapping[str, Any], prefix: str = "", source: str = "") -> T:
    """Build a parameter dataclass from flat dotted names; unknown keys under prefix are errors.

    Keys missing from ``flat`` take the dataclass default. Raises ParamError naming the key.
    """
    known = {s.name: s for s in specs(cls, prefix)}
    head = f"{prefix}." if prefix else ""
    for key in flat:
        if key.startswith(head) and key not in known and "." not in key[len(head):]:
            where = f"{source}: " if source else ""
            raise ParamError(
                f"{where}unknown parameter {key!r}; known under {prefix or 'top level'}: "
                + ", ".join(sorted(known))
            )
    kwargs = {}
    for name, spec in known.items():
        if name in flat:
            kwargs[name[len(head):]] = spec.validate(flat[name], source)
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except ParamError as exc:
            raise ParamError(f"{source}: {exc}" if source else str(exc)) from None
    return obj


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists are leaves)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name))
        else:
            out[name] = value
    return out


def to_flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    """A parameter dataclass as flat dotted names (inverse of ``build``)."""
    out = {}
    for s in specs(type(obj), prefix):
        out[s.name] = getattr(obj, s.name.rsplit(".", 1)[-1])
    return out


def read_yaml(path: str | Path, what: str, error: type[ValueError] = ParamError) -> Any:
    """Parse one YAML file; an unreadable file or bad YAML raises ``error`` naming the file
    (``what`` says which kind of file, e.g. "parameters file")."""
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None


def load_params_file(path: str | Path, node_name: str) -> dict[str, Any]:
    """Read a ROS 2 params file and return the flat parameters for ``node_name``.

    Sections ``/**`` (all nodes) and ``node_name`` (or ``/node_name``) are merged, the node's own
    section winning. A missing file, bad YAML or a file without ``ros__parameters`` raises
    ParamError naming the file.
    """
    path = Path(path)
    doc = read_yaml(path, "parameters file")
    if not isinstance(doc, Mapping):
        raise ParamError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    flat: dict[str, Any] = {}
    found = False
    for section in ("/**", node_name, "/" + node_name):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, Mapping) or not isinstance(body.get("ros__parameters"), Mapping):
            raise ParamError(f"{path}: section {section!r} must hold a 'ros__parameters' mapping")
        flat.update(flatten(body["ros__parameters"]))
        found = True
    if not found:
        raise ParamError(
            f"{path}: no section for node {node_name!r} (have: {', '.join(map(str, doc))})"
        )
    return flat


def parse_overrides(items: Iterable[str], source: str = "--set") -> dict[str, Any]:
    """``["mpc.horizon_steps=10", "mpc.q=[15, 10]"]`` -> flat dict; values are YAML scalars."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ParamError(f"{source}: {item!r} is not key=value")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ParamError(
                f"{source}: value of {key.strip()!r} is not valid YAML: {exc}") from None
    return out


def check_known(flat: Mapping[str, Any], groups: Mapping[str, type], source: str) -> None:
    """Refuse keys that belong to none of ``groups`` (prefix -> dataclass)."""
    names = {s.name for prefix, cls in groups.items() for s in specs(cls, prefix)}
    for key in flat:
        if key not in names:
            raise ParamError(
                f"{source}: unknown parameter {key!r}; known: {', '.join(sorted(names))}"
            )


def config_dir() -> Path:
    """The package's ``config/`` folder: the source tree's, or the installed share folder."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config"]
    import sys

    candidates.append(Path(sys.prefix) / "share" / "lettuce_harvester" / "config")
    try:  # an ament install (ROS); absent without ROS
        from ament_index_python.packages import get_package_share_directory  # type: ignore

        candidates.append(Path(get_package_share_directory("lettuce_harvester")) / "config")
    except Exception:
        pass
    for c in candidates:
        if c.is_dir():
            return c
    raise ParamError("cannot find the lettuce_harvester config/ folder "
                     f"(looked in {', '.join(map(str, candidates))})")
