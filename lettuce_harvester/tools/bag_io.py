"""rosbag2 input/output without ROS, through the pinned ``rosbags`` library (optional extra
``bag``: ``rosbags==0.11.9``).

Writing: :class:`BagWriter` wraps ``rosbags.rosbag2.Writer`` (format version 9, MCAP or
sqlite3 storage) with the ROS 2 Jazzy typestore, so every connection carries its message
definition (``ros2 bag info`` / ``ros2 bag play`` and Foxglove open the result).

Reading: :func:`read_topics` opens a bag with ``AnyReader`` and returns the deserialised
messages of the topics a tool needs, after checking everything that would otherwise turn into
a silently wrong or empty result:

* the path is a rosbag2 (a folder with ``metadata.yaml``, or a single ``.mcap`` / ``.db3``),
* the storage opens and every message can be read and deserialised (truncated or corrupt
  files raise :class:`CorruptBagError` with how far reading got),
* the needed topics exist (:class:`MissingTopicsError` names every missing one and lists what
  the bag has) with the expected message types (:class:`TopicTypeError`),
* the number of messages the storage yields per topic equals what ``metadata.yaml`` declares
  (:class:`CountMismatchError`; e.g. the ``talker`` bags recorded by ROS 2 declare 20 messages,
  and their sqlite3 table holds 20, but rosbags 0.11.9 yields none of them),
* header stamps of stamped topics never go backwards (:class:`StampOrderError`).

Every error is a :class:`BagError`, a ``ValueError`` whose message names the bag and what is
wrong, so the CLI prints it and exits with status 2; nothing partial is returned.

Topic names are matched relative to a namespace: a needed topic ``odom`` matches ``/odom`` and
``/<ns>/odom`` (ambiguous namespaces are an error naming the candidates).
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STORAGES = ("mcap", "sqlite3")


class BagError(ValueError):
    """A bag cannot be used; the message names the bag and what is missing or wrong."""


class NotABagError(BagError):
    """The path does not exist or is not a rosbag2."""


class CorruptBagError(BagError):
    """The storage file is truncated or corrupt (opening or reading it failed)."""


class MissingTopicsError(BagError):
    """Topics a tool needs are absent; ``missing`` lists them (relative names)."""

    def __init__(self, message: str, missing: Sequence[str]) -> None:
        super().__init__(message)
        self.missing = list(missing)


class TopicTypeError(BagError):
    """A needed topic has another message type than expected, or a type nobody can decode."""


class CountMismatchError(BagError):
    """The storage yields fewer (or more) messages than ``metadata.yaml`` declares."""


class StampOrderError(BagError):
    """Header stamps of a topic go backwards."""


def _rosbags() -> Any:
    try:
        import rosbags  # noqa: F401
    except ImportError:  # pragma: no cover - depends on the installation
        raise BagError("the rosbag tools need the optional extra 'bag' "
                       "(pip install 'rosbags==0.11.9')") from None
    from rosbags import highlevel, rosbag2, typesys

    return highlevel, rosbag2, typesys


_TYPESTORE: Any = None


def typestore() -> Any:
    """The ROS 2 Jazzy typestore (cached): message classes and CDR (de)serialisation."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _, _, typesys = _rosbags()
        _TYPESTORE = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    return _TYPESTORE


# ------------------------------------------------------------------------------ stamps


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Any:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    if ns < 0:
        raise ValueError(f"stamp {ns} ns is negative")
    cls = typestore().types["builtin_interfaces/msg/Time"]
    return cls(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


# ------------------------------------------------------------------------------ writing


class BagWriter:
    """A rosbag2 being written (format 9). Use as a context manager; the path must not exist.

    ``add(topic, msgtype)`` declares a connection (topic names are written absolute, a
    leading '/' is added), ``write(topic, t_ns, msg)`` serialises ``msg`` to CDR and stores it
    with log time ``t_ns`` (integer nanoseconds since the epoch). ``custom`` entries (strings)
    go into ``metadata.yaml``'s ``custom_data``.
    """

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown bag storage {storage!r}; expected one of "
                           + ", ".join(STORAGES))
        _, rosbag2, _ = _rosbags()
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; a bag is written to a new folder")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path}: parent folder {self.path.parent} does not exist")
        plugin = rosbag2.StoragePlugin.MCAP if storage == "mcap" else \
            rosbag2.StoragePlugin.SQLITE3
        self.storage = storage
        self.ts = typestore()
        self._writer = rosbag2.Writer(self.path, version=9, storage_plugin=plugin)
        self._conns: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self._writer.close()

    def add(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` carrying ``msgtype`` (e.g. ``nav_msgs/msg/Odometry``)."""
        name = "/" + topic.lstrip("/")
        if name in self._conns:
            return
        if msgtype not in self.ts.types:
            raise TopicTypeError(f"{self.path}: message type {msgtype!r} is not in the ROS 2 "
                                 "Jazzy typestore")
        self._conns[name] = self._writer.add_connection(name, msgtype, typestore=self.ts)
        self._types[name] = msgtype
        self.counts[name] = 0

    def write(self, topic: str, t_ns: int, msg: object) -> None:
        """Serialise and store one message at log time ``t_ns`` (ns since the epoch)."""
        name = "/" + topic.lstrip("/")
        conn = self._conns[name]
        self._writer.write(conn, int(t_ns), self.ts.serialize_cdr(msg, self._types[name]))
        self.counts[name] += 1

    def set_custom(self, key: str, value: str) -> None:
        """A string in ``metadata.yaml`` ``custom_data`` (kept by ``ros2 bag`` tools)."""
        self._writer.set_custom_data(key, str(value))


# ------------------------------------------------------------------------------ reading


@dataclass
class TopicInfo:
    """One connection as the bag declares it."""

    topic: str  # absolute name in the bag
    msgtype: str
    declared: int  # message count from metadata.yaml (or the storage's summary)
    read: int = 0  # messages the storage actually yielded


@dataclass
class BagSummary:
    """What a bag declares and what reading it yielded (all topics)."""

    path: Path
    storage: str
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int
    declared_total: int
    custom: dict[str, str] = field(default_factory=dict)

    @property
    def read_total(self) -> int:
        return sum(t.read for t in self.topics.values())

    def mismatches(self) -> list[TopicInfo]:
        """Topics whose yielded message count differs from the declared count."""
        return [t for t in self.topics.values() if t.read != t.declared]


@dataclass
class BagMessages:
    """Deserialised messages of the needed topics, keyed by the *relative* name asked for."""

    summary: BagSummary
    resolved: dict[str, str]  # relative name -> absolute topic in the bag
    messages: dict[str, list[tuple[int, Any]]]  # relative name -> [(log time ns, message)]

    @property
    def custom(self) -> dict[str, str]:
        return self.summary.custom


def _check_path(path: Path) -> Path:
    if not path.exists():
        raise NotABagError(f"{path}: no such file or folder (expected a rosbag2 folder)")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            files = sorted(p.name for p in path.iterdir())[:8]
            raise NotABagError(f"{path}: not a rosbag2 folder (no metadata.yaml; holds "
                               f"{', '.join(files) or 'nothing'})")
        return path
    if path.suffix not in (".mcap", ".db3"):
        raise NotABagError(f"{path}: not a rosbag2 (expected a folder with metadata.yaml, or "
                           "a .mcap / .db3 file)")
    return path


def _storage_of(path: Path) -> str:
    if path.is_file():
        return "mcap" if path.suffix == ".mcap" else "sqlite3"
    files = [p.suffix for p in path.iterdir()]
    return "mcap" if ".mcap" in files else "sqlite3" if ".db3" in files else "unknown"


def _custom_data(path: Path) -> dict[str, str]:
    if not path.is_dir():
        return {}
    import yaml

    try:
        doc = yaml.safe_load((path / "metadata.yaml").read_text())
        info = doc["rosbag2_bagfile_information"]
    except Exception:
        return {}
    custom = info.get("custom_data") or {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, Mapping) else {}


def sqlite_row_counts(path: Path) -> dict[str, int] | None:
    """Messages per topic counted directly in the sqlite3 ``messages`` table (None when the bag
    is not sqlite3 or the table cannot be read). Used to say where a count mismatch lies."""
    dbs = [path] if path.is_file() and path.suffix == ".db3" else (
        sorted(path.glob("*.db3")) if path.is_dir() else [])
    if not dbs:
        return None
    out: dict[str, int] = {}
    try:
        for db in dbs:
            con = sqlite3.connect(f"file:{db}?mode=ro&immutable=1", uri=True)
            try:
                rows = con.execute("SELECT t.name, COUNT(m.id) FROM topics t LEFT JOIN messages "
                                   "m ON m.topic_id = t.id GROUP BY t.name").fetchall()
            finally:
                con.close()
            for name, n in rows:
                out[str(name)] = out.get(str(name), 0) + int(n)
    except sqlite3.Error:
        return None
    return out


def _open_reader(path: Path) -> Any:
    highlevel = _rosbags()[0]
    reader = highlevel.AnyReader([path], default_typestore=typestore())
    try:
        reader.open()
    except Exception as exc:
        raise CorruptBagError(f"{path}: cannot open the bag ({type(exc).__name__}: {exc}); "
                              "truncated or corrupt storage file?") from None
    return reader


def resolve_topics(names: Iterable[str], available: Iterable[str]) -> tuple[dict[str, str],
                                                                            list[str]]:
    """Map relative topic names to the bag's absolute names: ``odom`` matches ``/odom`` or
    ``/<ns>/odom``. Returns (resolved, missing); raises BagError on an ambiguous match."""
    avail = list(available)
    resolved: dict[str, str] = {}
    missing: list[str] = []
    for name in names:
        rel = name.strip("/")
        exact = [t for t in avail if t.strip("/") == rel]
        cands = exact or [t for t in avail if t.endswith("/" + rel)]
        if not cands:
            missing.append(rel)
        elif len(cands) > 1:
            raise BagError(f"topic {rel!r} is ambiguous in this bag: {', '.join(cands)} "
                           "(several namespaces); record one namespace per bag")
        else:
            resolved[rel] = cands[0]
    return resolved, missing


def _count_error(path: Path, bad: list[TopicInfo], summary: BagSummary) -> CountMismatchError:
    rows = sqlite_row_counts(path)
    parts = []
    for t in bad:
        extra = f", sqlite3 table holds {rows[t.topic]}" if rows and t.topic in rows else ""
        parts.append(f"{t.topic}: metadata declares {t.declared}, storage yielded {t.read}{extra}")
    return CountMismatchError(
        f"{path}: message counts do not match the bag's metadata ({'; '.join(parts)}; "
        f"{summary.read_total} of {summary.declared_total} messages readable). The reader "
        "(rosbags) cannot read this bag's messages as recorded; refusing to report an empty "
        "or partial run. Re-record, or convert with `ros2 bag convert` on a ROS 2 machine.")


def inspect_bag(path: str | Path) -> BagSummary:
    """Open ``path``, read every message (without deserialising) and compare the counts with
    the metadata. Raises NotABagError / CorruptBagError / CountMismatchError."""
    p = _check_path(Path(path))
    reader = _open_reader(p)
    try:
        summary = _summary(p, reader)
        conns = list(reader.connections)
        try:
            for conn, _, _ in reader.messages(connections=conns):
                summary.topics[conn.topic].read += 1
        except Exception as exc:
            raise CorruptBagError(f"{p}: reading failed after {summary.read_total} messages "
                                  f"({type(exc).__name__}: {exc}); truncated or corrupt "
                                  "storage file") from None
    finally:
        reader.close()
    bad = summary.mismatches()
    if bad:
        raise _count_error(p, bad, summary)
    return summary


def _summary(p: Path, reader: Any) -> BagSummary:
    topics: dict[str, TopicInfo] = {}
    for c in reader.connections:
        info = topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0))
        info.declared += int(c.msgcount)
    return BagSummary(p, _storage_of(p), topics, int(reader.start_time or 0),
                      int(reader.end_time or 0), sum(t.declared for t in topics.values()),
                      _custom_data(p))


def read_topics(path: str | Path, needed: Mapping[str, str],
                optional: Mapping[str, str] | None = None,
                stamped: Iterable[str] = ()) -> BagMessages:
    """Deserialised messages of ``needed`` (relative name -> message type) and, when present,
    ``optional`` topics. ``stamped`` names topics whose ``header.stamp`` must not decrease.

    Raises NotABagError, CorruptBagError, MissingTopicsError (naming every missing needed
    topic), TopicTypeError, CountMismatchError or StampOrderError; never returns a partial read.
    """
    optional = dict(optional or {})
    p = _check_path(Path(path))
    reader = _open_reader(p)
    try:
        summary = _summary(p, reader)
        resolved, missing = resolve_topics(needed, summary.topics)
        if missing:
            have = ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(summary.topics.items()))
            raise MissingTopicsError(
                f"{p}: missing topic(s) {', '.join(missing)} (needed: "
                + ", ".join(f"{n} [{needed[n]}]" for n in needed)
                + f"); the bag has: {have or 'no topics'}", missing)
        opt_resolved, _ = resolve_topics(optional, summary.topics)
        resolved.update(opt_resolved)
        wanted = {**needed, **optional}
        for rel, topic in resolved.items():
            got = summary.topics[topic].msgtype
            if got != wanted[rel]:
                raise TopicTypeError(f"{p}: topic {topic} has type {got}, expected "
                                     f"{wanted[rel]}")
        by_topic = {v: k for k, v in resolved.items()}
        out: dict[str, list[tuple[int, Any]]] = {rel: [] for rel in resolved}
        conns = [c for c in reader.connections if c.topic in by_topic]
        done = 0
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                summary.topics[conn.topic].read += 1
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:
                    raise TopicTypeError(
                        f"{p}: cannot decode message {summary.topics[conn.topic].read} on "
                        f"{conn.topic} as {conn.msgtype} ({type(exc).__name__}: {exc}); "
                        "unknown or mismatching message definition") from None
                out[by_topic[conn.topic]].append((int(t_ns), msg))
                done += 1
        except BagError:
            raise
        except Exception as exc:
            raise CorruptBagError(f"{p}: reading failed after {done} messages "
                                  f"({type(exc).__name__}: {exc}); truncated or corrupt "
                                  "storage file") from None
    finally:
        reader.close()
    sub = BagSummary(p, summary.storage, {t: summary.topics[t] for t in by_topic},
                     summary.start_ns, summary.end_ns,
                     sum(summary.topics[t].declared for t in by_topic), summary.custom)
    bad = sub.mismatches()
    if bad:
        raise _count_error(p, bad, sub)
    for rel in stamped:
        if rel in out:
            check_stamps(p, resolved[rel], [stamp_to_ns(m.header.stamp) for _, m in out[rel]])
    return BagMessages(summary, resolved, out)


def check_stamps(path: Path, topic: str, stamps_ns: Sequence[int]) -> None:
    """Raise StampOrderError when a header stamp is earlier than the one before it."""
    for i in range(1, len(stamps_ns)):
        if stamps_ns[i] < stamps_ns[i - 1]:
            raise StampOrderError(
                f"{path}: header stamps on {topic} go backwards at message {i + 1}: "
                f"{stamps_ns[i - 1] / 1e9:.9f} s then {stamps_ns[i] / 1e9:.9f} s "
                "(non-monotonic stamps: clock jump or mixed recordings)")


# --------------------------------------------------------------------- small geometry helpers


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``theta`` (rad) about +z."""
    return (0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta))


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Rotation about +z (rad) of a quaternion (planar poses: x = y = 0)."""
    if x == 0.0 and y == 0.0:
        return 2.0 * math.atan2(z, w) if w >= 0.0 else 2.0 * math.atan2(-z, -w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
