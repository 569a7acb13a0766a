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
import re
import reprlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml
from yaml.composer import Composer, ComposerError
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import AliasEvent, ScalarEvent
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import Resolver
from yaml.scanner import Scanner

T = TypeVar("T")

Scalar = bool | int | float | str


class ParamError(ValueError):
    """A parameter or parameter file is invalid; the message names the file, key and range."""


MAX_ACTUATOR_LATENCY_S = 2.0
"""The one limit on the command-to-track latency, s: the field's ``conditions.actuator_latency``,
the ECU emulator's ``ecu.switching_delay_s`` (which ``--can virtual`` sets from the field) and
``mpc.actuator_delay_s`` all accept [0, MAX_ACTUATOR_LATENCY_S]."""

ROS_STANDARD_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""Parameters every ROS 2 (Jazzy) node has; a params file may set them (typically in ``/**``),
and our loaders let them pass instead of calling them unknown. ``qos_overrides.*`` too."""


def is_ros_standard(key: str) -> bool:
    """True for a parameter every ROS 2 node owns (``use_sim_time``, ``qos_overrides....``)."""
    return key in ROS_STANDARD_PARAMETERS or key.startswith("qos_overrides.")


# --------------------------------------------------------------- bounded messages and numbers


class _ShortRepr(reprlib.Repr):
    """reprlib with small limits; an integer too long to print is described, not printed
    (``repr`` of an int over 4300 digits raises ValueError, and is slow well before)."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxtuple = self.maxlist = self.maxset = self.maxdict = 6
        self.maxstring = 60
        self.maxother = 60

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 10_000:
            return f"<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>"
        text = repr(x)
        if len(text) <= 40:
            return text
        return f"{text[:12]}...{text[-6:]} ({len(text.lstrip('-'))} digits)"


_SHORT = _ShortRepr()


def clip(text: str, limit: int = 300) -> str:
    """``text`` cut to at most ``limit`` characters (``...`` marks the cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` in at most ``limit`` characters, whatever the value: a YAML alias bomb,
    a 10**400 integer, a megabyte string. Every error message about a value uses this."""
    try:
        text = _SHORT.repr(value)
    except (ValueError, TypeError, RecursionError):
        text = f"<a {type(value).__name__}>"
    return clip(text, limit)


_SCIENTIFIC = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")


def finite_float(value: Any) -> float:
    """A value where a number is expected, as a finite float.

    Accepts int and float (not bool), and strings in scientific notation such as ``1e6`` or
    ``2.5e-3``, which YAML 1.1 (so PyYAML) reads as strings. Raises ValueError whose text says
    what is wrong: "is not a number", "is too large for a float" or "is not finite".
    """
    if isinstance(value, str) and len(value) <= 64 and _SCIENTIFIC.fullmatch(value.strip()):
        value = float(value)
        if math.isinf(value):
            raise ValueError("is too large for a float")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("is not a number")
    try:
        out = float(value)
    except OverflowError:
        raise ValueError("is too large for a float") from None
    if not math.isfinite(out):
        raise ValueError("is not finite")
    return out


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
                f"{where}{self.name} = {short_repr(value)} {why}; expected {self.range_text()} "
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
            try:
                value = finite_float(value)
            except ValueError as exc:
                raise fail(str(exc)) from None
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
                f"{where}unknown parameter {short_repr(key)}; known under "
                f"{prefix or 'top level'}: "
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


# -------------------------------------------------------------------------- bounded YAML

MAX_YAML_BYTES = 1024 * 1024
"""Largest YAML file read, bytes (parameter, field and calibration files are kilobytes; a MiB
takes PyYAML seconds to parse)."""
MAX_YAML_DEPTH = 64
"""Deepest nesting of sequences and mappings accepted (our files nest at most 5 levels)."""
MAX_YAML_ALIASED = 1_000_000
"""Most that aliases may add to a document, in nodes plus scalar characters with every alias
expanded. An alias bomb ("billion laughs") is a few hundred bytes that expand to 10**9 nodes:
anything that walks it (``repr`` in an error message, ``str`` of a name, ``flatten``) would
never finish. Plain text, without aliases, is bounded by MAX_YAML_BYTES instead."""


class _BoundedComposer(Composer):
    """PyYAML's composer with limits, checked while composing, before any Python object exists:
    nesting deeper than MAX_YAML_DEPTH (it would end in RecursionError), an alias inside its
    own anchor (a recursive document), aliases adding more than MAX_YAML_ALIASED. Works over
    the pure-Python parser and over libyaml's (``CParser``): both pull events lazily, so a
    refusal comes before the rest of the text is parsed."""

    def _init_limits(self) -> None:
        self._depth = 0
        self._expanded = 0  # nodes + scalar characters so far, aliases expanded
        self._aliased = 0  # the part of _expanded that aliases added
        self._open_anchors: set[str] = set()  # anchors whose node is being composed
        self._anchor_size: dict[str, int] = {}  # expanded size of each finished anchor

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            if event.anchor in self._open_anchors:
                raise ComposerError(None, None, f"alias *{clip(str(event.anchor), 40)} "
                                    "refers to a node that contains it (a recursive document)",
                                    event.start_mark)
            size = self._anchor_size.get(event.anchor, 1)
            self._expanded += size
            self._aliased += size
            if self._aliased > MAX_YAML_ALIASED:
                raise ComposerError(None, None, "aliases expand the document by more than "
                                    f"{MAX_YAML_ALIASED:,} nodes and characters (an alias "
                                    "bomb?)", event.start_mark)
            return Composer.compose_node(self, parent, index)
        if self._depth >= MAX_YAML_DEPTH:
            raise ComposerError(None, None, f"nesting deeper than {MAX_YAML_DEPTH} levels",
                                event.start_mark)
        anchor = event.anchor
        before = self._expanded
        self._expanded += 1 + (len(event.value) if isinstance(event, ScalarEvent) else 0)
        self._depth += 1
        if anchor is not None:
            self._open_anchors.add(anchor)
        try:
            node = Composer.compose_node(self, parent, index)
        finally:
            self._depth -= 1
            self._open_anchors.discard(anchor)
        if anchor is not None:
            self._anchor_size[anchor] = self._expanded - before
        return node


class _BoundedConstructor(SafeConstructor):
    """SafeConstructor whose failures on a bad scalar (an integer of 5000 digits, ``!!float
    x``, the date 2024-13-01: ValueError, not a YAML error) become YAML errors with the line."""

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        if node.tag == "tag:yaml.org,2002:int" and isinstance(node.value, str) \
                and len(node.value) > 4000:
            raise ConstructorError(None, None, f"an integer of {len(node.value)} digits is "
                                   "too large", node.start_mark)
        try:
            return SafeConstructor.construct_object(self, node, deep)
        except (ValueError, TypeError, LookupError, ArithmeticError) as exc:  # ``!!float ''``
            raise ConstructorError(None, None, f"cannot read {short_repr(node.value, 60)} as "
                                   f"{node.tag.rsplit(':', 1)[-1]}: {clip(str(exc), 120)}",
                                   node.start_mark) from None


class _PyLoader(Reader, Scanner, Parser, _BoundedComposer, _BoundedConstructor, Resolver):
    """The bounded loader over PyYAML's pure-Python parser."""

    def __init__(self, stream: str) -> None:
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self._init_limits()


if getattr(yaml, "__with_libyaml__", False):
    from yaml.cyaml import CParser

    class _CLoader(_BoundedComposer, CParser, _BoundedConstructor, Resolver):  # type: ignore
        """The bounded loader over libyaml's parser (about ten times faster; the parser
        rcl uses for ROS params files). The Python composer comes first in the MRO, so
        CParser only supplies events."""

        def __init__(self, stream: str) -> None:
            CParser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            self._init_limits()

    _LOADER: type = _CLoader
else:  # pragma: no cover - PyYAML built without libyaml
    _LOADER = _PyLoader


def _yaml_reason(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: `` at line L, column C: what`` (PyYAML's own text spans
    several lines, with a snippet and a caret)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    if problem is None:
        return ": " + clip(" ".join(str(exc).split()), 300)
    context = getattr(exc, "context", None)
    what = f"{context}: {problem}" if context else str(problem)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{at}: {clip(' '.join(what.split()), 300)}"


def parse_yaml(text: str, source: str, error: type[ValueError] = ParamError,
               loader: type | None = None) -> Any:
    """Parse one YAML document within the limits above (MAX_YAML_DEPTH, MAX_YAML_ALIASED);
    bad or excessive YAML raises ``error`` naming ``source`` (a file, ``--set``...).
    ``loader``: the pure-Python one (``_PyLoader``) or, by default, libyaml's when present."""
    ld = None
    try:
        ld = (loader or _LOADER)(text)
        return ld.get_single_data()
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML{_yaml_reason(exc)}") from None
    except (ValueError, TypeError, LookupError, ArithmeticError, RecursionError) as exc:
        raise error(f"{source}: not valid YAML: {clip(str(exc), 200)}") from None
    finally:
        if ld is not None:
            ld.dispose()


def _decode(data: bytes) -> str:
    """UTF-8 (or UTF-16 with a byte-order mark, which YAML allows) -> text; UnicodeError."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return data.decode("utf-16")
    return data.decode("utf-8")


def read_text(path: str | Path, what: str, error: type[ValueError] = ParamError) -> str:
    """A small text file's content: an unreadable file, a file over MAX_YAML_BYTES or text that
    is not UTF-8 raises ``error`` naming the file (``what``: e.g. "parameters file")."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = f.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    if len(data) > MAX_YAML_BYTES:
        raise error(f"{path}: {what} is larger than {MAX_YAML_BYTES // 2**20} MiB; expected a "
                    "small YAML file")
    try:
        return _decode(data)
    except UnicodeDecodeError as exc:
        raise error(f"{path}: {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at "
                    f"offset {exc.start}); expected a UTF-8 YAML file") from None


def read_yaml(path: str | Path, what: str, error: type[ValueError] = ParamError) -> Any:
    """Parse one YAML file; an unreadable file, a file over MAX_YAML_BYTES, text that is not
    UTF-8, bad YAML or a document over the limits of ``parse_yaml`` raises ``error`` naming
    the file (``what`` says which kind of file, e.g. "parameters file")."""
    return parse_yaml(read_text(path, what, error), str(path), error)


def _some_keys(mapping: Mapping[Any, Any], at_most: int = 10) -> str:
    """The first keys of ``mapping``, bounded, for an error message."""
    keys = [short_repr(k, 40) for _, k in zip(range(at_most), mapping, strict=False)]
    return ", ".join(keys) + (", ..." if len(mapping) > at_most else "")


def load_params_file(path: str | Path, node_name: str) -> dict[str, Any]:
    """Read a ROS 2 params file and return the flat parameters for ``node_name``.

    Sections ``/**`` (all nodes) and ``node_name`` (or ``/node_name``) are merged, the node's own
    section winning. A missing file, bad YAML or a file without ``ros__parameters`` raises
    ParamError naming the file. ROS-standard parameters such as ``use_sim_time`` are returned
    like the others (``check_known`` lets them pass).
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
        raise ParamError(f"{path}: no section for node {node_name!r} (have: {_some_keys(doc)})")
    return flat


def parse_overrides(items: Iterable[str], source: str = "--set",
                    groups: Mapping[str, type] | None = None) -> dict[str, Any]:
    """``["mpc.horizon_steps=10", "mpc.q=[15, 10]"]`` -> flat dict; values are YAML scalars.

    With ``groups`` (prefix -> dataclass) every key and value is also checked on its own, so a
    bad one is reported as ``source`` (``--set``), not as the params file it is merged into.
    """
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ParamError(f"{source}: {short_repr(item)} is not key=value")
        out[key] = parse_yaml(text, f"{source}: value of {short_repr(key)}")
    if groups is not None:
        check_known(out, groups, source)
        known = {s.name: s for prefix, cls in groups.items() for s in specs(cls, prefix)}
        for key, value in out.items():
            if key in known:
                known[key].validate(value, source)
    return out


def with_overrides(source: str, overrides: Mapping[str, Any], label: str = "--set") -> str:
    """The source name of a file with overrides merged in: ``config/mpc.yaml + --set``."""
    return f"{source} + {label}" if overrides else source


def check_known(flat: Mapping[str, Any], groups: Mapping[str, type], source: str) -> None:
    """Refuse keys that belong to none of ``groups`` (prefix -> dataclass); ROS-standard
    parameters (``use_sim_time``...) pass."""
    names = {s.name for prefix, cls in groups.items() for s in specs(cls, prefix)}
    for key in flat:
        if key not in names and not is_ros_standard(key):
            raise ParamError(
                f"{source}: unknown parameter {short_repr(key)}; known: "
                f"{', '.join(sorted(names))}"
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
