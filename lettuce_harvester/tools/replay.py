"""Replay a recorded run (a bag from ``simulate --bag`` or from ``ros2 bag record`` on the
harvester) against new controller parameters.

Messages are read through the nodes' conversions (``nodes/conversions.py``: REP-103 on the
wire, core frames here). Times are header stamps in seconds from the bag's time origin (the
recorder's, else the first odometry stamp); ``track_command`` has no header, so its log times
are moved onto the stamp clock by the median log-minus-stamp offset of odometry.

Open loop (:func:`replay_open_loop`): the recorded camera frames (``lettuce/detections``) and
poses (``odom``) are fed to a fresh RowController stepped every ``mpc.control_period_s`` from
the bag's time origin (step k at t = k * Delta t, s), as the mpc_controller node feeds it.
Each step ingests the newest frame stamped since the previous step (older ones in between are
counted as skipped), with the pose interpolated from odometry at the frame's stamp; the step's
own pose is odometry at t. The new commands are compared with the recorded ``track_command``
for that period (the latest sent by t + Delta t / 2, allowing for compute and transport time):
how often, when and where (tip position along the row, m) they differ, and the solve times of
both (recorded: the simulator's metrics, or the node's 1 Hz diagnostics windows).

Closed loop (:func:`reconstruct_row` + :func:`replay_closed_loop`): the row is rebuilt from the
bag -- every frame's heads moved to the field frame with the odometry pose at its stamp and
merged across frames by the controller's own HeadTracker (association gate, confirmation,
in-view miss counting), then split into heads and off-row plants (weeds) by its RowGate -- and
the new parameters are simulated on it (start pose = first odometry pose; conditions, seed and
true vehicle from the bag's metadata when the simulator recorded it, else an ideal camera and
plant). The recorded run is scored on the same reconstructed heads with the odometry tip path,
so d_lc (m) and command changes compare like with like. On a harvester's bag odometry is an
estimate, so the recorded d_lc is as good as the odometry.

Nothing partial is reported as complete: a recorded run marked incomplete, or a replay that does
not cover the recording, has ``complete = False``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..control.commands import TrackCommand
from ..control.config import (
    NODE_NAME,
    ControllerConfig,
    config_from_flat,
    load_controller_config,
    make_controller,
)
from ..control.detections import Detections
from ..control.geometry import Pose, field_to_vehicle, tip_position
from ..control.harvest_log import HarvestLog, HarvestRecord
from ..control.row_gate import RowGate
from ..params import ParamError, build, flatten, parse_overrides
from ..perception.tracking import HeadTracker
from ..sim.config import SimConfig, SimParams
from ..sim.field import Conditions, Field, field_from_dict
from ..sim.metrics import command_changes, d_lc, run_metrics, summarise_times
from .bag_io import BagError, read_topics, stamp_to_ns
from .bag_record import CUSTOM, T_COMMAND, T_DETECTIONS, T_DIAG, T_ODOM, T_STATE, T_TRUTH, TYPES

EPS_S = 1e-6  # s: stamps closer than this count as the same instant
ODOM_LIMIT_M = 1.0e4  # m: odometry further than this from the odom origin is refused as absurd
ODOM_FRAME = "odom"
INT64_MAX = 2**63 - 1


# ------------------------------------------------------------------------------ the bag


@dataclass
class BagRun:
    """A recording in the package's units: seconds from the time origin, field-frame metres."""

    path: Path
    origin_ns: int
    odom_t: np.ndarray  # (K,) s
    odom: np.ndarray  # (K, 3) x, y, theta (m, m, rad)
    det_t: np.ndarray  # (F,) s
    det_points: list[np.ndarray]  # F x (n, 2) vehicle frame, m
    cmd_t: np.ndarray | None = None  # (M,) s, log times of track_command
    cmd: np.ndarray | None = None  # (M,) TrackCommand values
    state_t: np.ndarray | None = None
    state: np.ndarray | None = None
    solve_windows: list[dict[str, float]] = field(default_factory=list)  # diagnostics
    truth_heads: np.ndarray | None = None  # (n, 2) from sim/lettuce_truth
    truth_weeds: np.ndarray | None = None
    custom: dict[str, str] = field(default_factory=dict)
    # messages dropped while reading, per reason (odom_wrong_frame, odom_absurd, ...)
    read_counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what reading changed (sorted, dropped)

    @property
    def recorded_by_simulate(self) -> bool:
        """The bag carries this package's recorder metadata (``simulate --bag``)."""
        return any(k.startswith(CUSTOM) for k in self.custom)

    @property
    def recorded_complete(self) -> bool | None:
        """The recorder's word on the run (None: not recorded by this package). A bag of ours
        without the word (cut short) is incomplete."""
        v = self.custom.get(CUSTOM + "complete")
        if v is None:
            return False if self.recorded_by_simulate else None
        return v == "true"

    @property
    def duration_s(self) -> float:
        return float(self.odom_t[-1] - self.odom_t[0]) if len(self.odom_t) else 0.0

    def pose_at(self, t: float) -> Pose | None:
        """Odometry pose at t (s): the message stamped at t, else linear interpolation between
        the neighbours; None outside the recorded span."""
        ts = self.odom_t
        i = int(np.searchsorted(ts, t - EPS_S))
        if i < len(ts) and abs(ts[i] - t) <= EPS_S:
            return Pose(*(float(v) for v in self.odom[i]))
        if i == 0 or i >= len(ts):
            return None
        f = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        a, b = self.odom[i - 1], self.odom[i]
        return Pose(*(float(v) for v in a + f * (b - a)))

    def recorded_solve_ms(self) -> dict[str, float | None]:
        """Solve times of the recorded run (ms): the simulator's own summary when it stored
        its metrics, else from the controller's diagnostics windows (mean of the window means,
        the largest window p99 and max; no median)."""
        text = self.custom.get(CUSTOM + "metrics")
        if text:
            what = f"{self.path}: custom_data {CUSTOM}metrics"
            try:
                doc = json.loads(text)
            except (ValueError, RecursionError) as exc:
                raise BagError(f"{what} is not valid JSON ({_short(exc)})") from None
            if not isinstance(doc, dict):
                raise BagError(f"{what} is a JSON {type(doc).__name__}; expected an object "
                               "(the run's metrics)")
            st = doc.get("solve_time_ms")
            if isinstance(st, dict):
                out = {k: st.get(k) for k in ("mean", "p50", "p99", "max")}
                if not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                         and math.isfinite(v)) for v in out.values()):
                    raise BagError(f"{what}: solve_time_ms holds a value that is not a finite "
                                   "number (ms)")
                return out
        w = [x for x in self.solve_windows if x.get("solve_max_ms", 0.0) > 0.0]
        if not w:
            return {"mean": None, "p50": None, "p99": None, "max": None}
        return {"mean": sum(x.get("solve_mean_ms", 0.0) for x in w) / len(w), "p50": None,
                "p99": max(x.get("solve_p99_ms", 0.0) for x in w),
                "max": max(x.get("solve_max_ms", 0.0) for x in w)}

    def command_at(self, t: float, lead_s: float = 0.0) -> int | None:
        """The recorded command sent latest at or before t + ``lead_s`` (s). The open loop
        uses half a control period as lead: the command a controller decided for the period
        at t, even if it was logged a little after t (compute and transport time)."""
        if self.cmd_t is None or self.cmd is None:
            return None
        i = int(np.searchsorted(self.cmd_t, t + lead_s + EPS_S, side="right")) - 1
        return None if i < 0 else int(self.cmd[i])


def _ros_xy(points: Any) -> np.ndarray:
    return np.array([(p.x, p.y) for p in points], dtype=float).reshape(-1, 2)


def _convert(path: Path, topic: str, i: int, fn: Any, *args: Any) -> Any:
    """Run a nodes/conversions reader; its ConversionError becomes a BagError naming the
    message."""
    from ..nodes.conversions import ConversionError

    try:
        return fn(*args)
    except ConversionError as exc:
        raise BagError(f"{path}: message {i + 1} on {topic} is unusable ({exc})") from None


def _short(exc: BaseException, limit: int = 200) -> str:
    text = str(exc).replace("\n", " ")
    return text if len(text) <= limit else text[:limit] + "..."


def _time_origin(path: Path, custom: dict[str, str], first_odom_ns: int) -> int:
    """The recorder's time origin (ns): a decimal integer in [0, 2^63); else the first
    odometry stamp."""
    key = CUSTOM + "time_origin_ns"
    if key not in custom:
        return first_odom_ns
    text = custom[key].strip()
    if not text.isdigit() or len(text) > 19 or int(text) > INT64_MAX:
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise BagError(f"{path}: custom_data {key} = {shown!r}; expected integer nanoseconds "
                       f"in [0, {INT64_MAX}]")
    return int(text)


def _frame_ok(frame: str, expected: str) -> bool:
    f = frame.strip("/")
    return f == expected or f.endswith("/" + expected)


def storage_order_inversions(path: Path, topics: list[str]) -> dict[str, int] | None:
    """Per absolute topic, how many messages have a log time earlier than the message stored
    before them *in storage order* (a recorder writes each topic in receive order, so any
    inversion means edited, merged or corrupt timing). The readers return messages sorted by
    log time, which hides it; this scans the storage files. None when they cannot be scanned
    (the normal read has already validated the bag)."""
    files = [path] if path.is_file() else sorted(
        [*path.glob("*.mcap"), *path.glob("*.db3")])
    last: dict[str, int] = {}
    out = {t: 0 for t in topics}

    def see(topic: str, t_ns: int) -> None:
        if topic in last and t_ns < last[topic]:
            out[topic] += 1
        last[topic] = t_ns

    try:
        for f in files:
            if f.suffix == ".mcap":
                from rosbags.rosbag2.storage_mcap import McapReader

                reader = McapReader(f)
                reader.open()
                try:
                    conns = [c for c in reader.connections if c.topic in out]
                    for conn, t_ns, _ in reader.messages_scan(conns):
                        see(conn.topic, int(t_ns))
                finally:
                    reader.close()
            else:
                import sqlite3

                con = sqlite3.connect(f"file:{f}?mode=ro&immutable=1", uri=True)
                try:
                    marks = ",".join("?" * len(topics))
                    rows = con.execute(
                        "SELECT t.name, m.timestamp FROM messages m JOIN topics t ON "
                        f"m.topic_id = t.id WHERE t.name IN ({marks}) ORDER BY m.id", topics)
                    for name, t_ns in rows:
                        see(str(name), int(t_ns))
                finally:
                    con.close()
    except Exception:  # a diagnostic scan only; the bag itself was read successfully
        return None
    return out


def load_bag_run(path: str | Path, need_commands: bool = True) -> BagRun:
    """Read detections + odometry (+ commands) from a bag; BagError on anything unusable.

    Odometry messages in another frame than ``odom``, with a non-finite or absurd pose (beyond
    ``ODOM_LIMIT_M``) or an unusable orientation are dropped and counted
    (``BagRun.read_counts``, with a note); a bag without usable odometry is refused.
    Headerless topics (``track_command``, ``tracks/state``) whose messages are stored out of
    log-time order are refused, with the count (:func:`storage_order_inversions`)."""
    needed = {T_DETECTIONS: TYPES[T_DETECTIONS], T_ODOM: TYPES[T_ODOM]}
    optional = {T_STATE: TYPES[T_STATE], T_DIAG: TYPES[T_DIAG], T_TRUTH: TYPES[T_TRUTH]}
    (needed if need_commands else optional)[T_COMMAND] = TYPES[T_COMMAND]
    bm = read_topics(path, needed, optional, stamped=(T_DETECTIONS, T_ODOM))
    msgs = bm.messages
    p = Path(path)
    odom = msgs[T_ODOM]
    t_odom = bm.resolved.get(T_ODOM, T_ODOM)
    if not odom:
        raise BagError(f"{p}: topic {t_odom} holds no messages; a replay needs odometry")
    if not msgs[T_DETECTIONS]:
        raise BagError(f"{p}: topic {bm.resolved[T_DETECTIONS]} holds no messages; a replay "
                       "needs camera detections")
    from ..nodes import conversions as cv

    frames = {m.header.frame_id.strip("/") for _, m in msgs[T_DETECTIONS]}
    if not all(f == "base_link" or f.endswith("/base_link") for f in frames):
        raise BagError(f"{p}: detections are in frame(s) {sorted(frames)}; expected base_link")
    custom = dict(bm.custom)
    dropped: dict[str, int] = {}
    notes: list[str] = []
    kept: list[tuple[int, int, tuple[float, float, float]]] = []  # (log ns, stamp ns, pose)
    other_frames: set[str] = set()
    for t_log, m in odom:
        frame = str(m.header.frame_id)
        if not _frame_ok(frame, ODOM_FRAME):
            other_frames.add(frame)
            dropped["odom_wrong_frame"] = dropped.get("odom_wrong_frame", 0) + 1
            continue
        try:
            _, pose = cv.odometry_to_pose(m, None)
        except cv.ConversionError as exc:
            key = f"odom_{exc.reason}"
            dropped[key] = dropped.get(key, 0) + 1
            continue
        if not (abs(pose.x) <= ODOM_LIMIT_M and abs(pose.y) <= ODOM_LIMIT_M):
            dropped["odom_absurd"] = dropped.get("odom_absurd", 0) + 1
            continue
        kept.append((int(t_log), stamp_to_ns(m.header.stamp), tuple(pose)))
    if dropped:
        parts = ", ".join(f"{n} {k}" for k, n in sorted(dropped.items()))
        where = f" (frames {sorted(other_frames)}, expected {ODOM_FRAME!r})" \
            if other_frames else ""
        if not kept:
            raise BagError(f"{p}: topic {t_odom} holds no usable odometry: all {len(odom)} "
                           f"messages refused ({parts}){where}; a replay needs odometry in "
                           f"frame {ODOM_FRAME!r} with |x|, |y| <= {ODOM_LIMIT_M:g} m")
        notes.append(f"{sum(dropped.values())} of {len(odom)} odometry messages dropped "
                     f"({parts}){where}")
    odom_ns = np.array([s_ns for _, s_ns, _ in kept], dtype=np.int64)
    # Int8 topics have no header: put their log (receive) times on the header-stamp clock with
    # the median log-minus-stamp offset of odometry (0 for simulator bags; with a graph on
    # /clock recorded without --use-sim-time it is the wall-minus-sim offset).
    offset = int(np.median(np.array([t for t, _, _ in kept], dtype=np.int64) - odom_ns))
    origin = _time_origin(p, custom, int(odom_ns[0]))

    def rel(ns: Any) -> np.ndarray:
        return (np.asarray(ns, dtype=np.int64) - origin) / 1e9

    pose = np.array([q for _, _, q in kept], dtype=float).reshape(-1, 3)
    dets = [cv.rep103_to_vehicle(_ros_xy(q.position for q in m.poses))
            for _, m in msgs[T_DETECTIONS]]
    run = BagRun(p, origin, rel(odom_ns), pose,
                 rel([stamp_to_ns(m.header.stamp) for _, m in msgs[T_DETECTIONS]]), dets,
                 custom=custom, read_counts=dict(dropped), notes=notes)
    headerless = [bm.resolved[t] for t in (T_COMMAND, T_STATE) if msgs.get(t)]
    inv = storage_order_inversions(p, headerless) if headerless else None
    for topic, n in (inv or {}).items():
        if n:
            rel_name = next(k for k, v in bm.resolved.items() if v == topic)
            run.read_counts[f"{rel_name}_out_of_order"] = n
            raise BagError(
                f"{p}: {n} of {len(msgs[rel_name])} messages on {topic} are stored out of "
                "log-time order (logged earlier than the message stored before them); this "
                "topic has no header stamp, so its timing cannot be trusted: refusing to "
                "replay (re-record, or fix the log times)")
    if msgs.get(T_COMMAND):
        t_cmd = bm.resolved[T_COMMAND]
        run.cmd_t = rel([t - offset for t, _ in msgs[T_COMMAND]])
        run.cmd = np.array([int(_convert(p, t_cmd, i, cv.int8_to_command, m))
                            for i, (_, m) in enumerate(msgs[T_COMMAND])], dtype=int)
    if msgs.get(T_STATE):
        run.state_t = rel([t - offset for t, _ in msgs[T_STATE]])
        run.state = np.array([m.data for _, m in msgs[T_STATE]], dtype=int)
    for _, m in msgs.get(T_DIAG, []):
        for st in cv.diagnostic_array_to_statuses(m):
            if st.name.endswith(": controller"):
                vals = {}
                for k in ("solve_mean_ms", "solve_p99_ms", "solve_max_ms"):
                    try:
                        vals[k] = float(st.values.get(k, ""))
                    except ValueError:
                        continue
                run.solve_windows.append(vals)
    if msgs.get(T_TRUTH):
        marks = msgs[T_TRUTH][-1][1].markers

        def plants(ns: str) -> np.ndarray:
            pts = [_ros_xy(mk.points) if len(mk.points) else _ros_xy([mk.pose.position])
                   for mk in marks if mk.ns == ns]
            return cv.rep103_to_vehicle(np.vstack(pts) if pts else np.zeros((0, 2)))

        run.truth_heads, run.truth_weeds = plants("lettuce"), plants("weeds")
    return run


# ------------------------------------------------------------------------------ parameters


_PARSE_ERRORS = (yaml.YAMLError, RecursionError, OverflowError, TypeError, AttributeError,
                 ValueError)


def _recorded_yaml(run: BagRun, key: str, what: str) -> Any:
    """The YAML document in custom_data ``lettuce_harvester.<key>`` (None if absent); a
    BagError naming the bag and the record when it is not a YAML mapping."""
    text = run.custom.get(CUSTOM + key)
    if not text:
        return None
    name = f"{run.path}: custom_data {CUSTOM}{key} ({what})"
    try:
        doc = yaml.safe_load(text)
    except _PARSE_ERRORS as exc:
        raise BagError(f"{name} is not valid YAML ({type(exc).__name__}: {_short(exc)})") \
            from None
    if not isinstance(doc, dict):
        raise BagError(f"{name} is a YAML {type(doc).__name__}; expected a mapping")
    return doc


def recorded_config(run: BagRun) -> ControllerConfig | None:
    """The controller configuration the simulator stored in the bag (None if absent)."""
    doc = _recorded_yaml(run, "params", "recorded controller params")
    if doc is None:
        return None
    try:
        flat = flatten(doc[NODE_NAME]["ros__parameters"])
    except (KeyError, TypeError, AttributeError, RecursionError):
        raise BagError(f"{run.path}: custom_data {CUSTOM}params is not an {NODE_NAME} "
                       "params file") from None
    try:
        return config_from_flat(flat, f"{run.path} (recorded params)")
    except ParamError:
        raise
    except _PARSE_ERRORS as exc:
        raise BagError(f"{run.path}: custom_data {CUSTOM}params holds unusable values "
                       f"({type(exc).__name__}: {_short(exc)})") from None


def replay_config(run: BagRun, params_file: str | Path | None = None,
                  overrides: list[str] | None = None) -> tuple[ControllerConfig, str]:
    """The parameters to replay with, and where they came from: ``params_file`` if given,
    else the recorded ones, else the package default -- but never the default for a bag
    recorded by ``simulate`` (its params are part of the recording: a bag without them was
    cut short, BagError); then ``key=value`` overrides."""
    over = parse_overrides(overrides or [])
    if params_file is not None:
        return load_controller_config(params_file, "mpc", overrides or []), str(params_file)
    rec = recorded_config(run)
    if rec is not None:
        src = "recorded params" + (" + --set" if over else "")
        return rec.replace(over, src) if over else rec, src
    if run.recorded_by_simulate:
        raise BagError(f"{run.path}: recorded by lettuce-harvester simulate but has no "
                       f"custom_data {CUSTOM}params (recording cut short?); refusing to "
                       "replay with default parameters: pass --params FILE to choose them")
    return load_controller_config(None, "mpc", overrides or []), "config/mpc.yaml (default)"


def recorded_sim(run: BagRun) -> tuple[SimConfig, Conditions | None]:
    """Simulator settings and field conditions stored by the recorder (defaults if absent)."""
    sim = SimConfig()
    doc = _recorded_yaml(run, "sim", "recorded simulator settings")
    if doc is not None:
        if not (set(doc) <= {"sim", "vehicle"}
                and all(isinstance(v, dict) for v in doc.values())):
            raise BagError(f"{run.path}: custom_data {CUSTOM}sim (recorded simulator settings) "
                           "is invalid: expected the mappings 'sim' and 'vehicle', got "
                           + ", ".join(f"{k!s:.40}: {type(v).__name__}"
                                       for k, v in list(doc.items())[:5]))
        try:
            flat = flatten(doc)
            sim = SimConfig(sim=build(SimParams, flat, "sim", "recorded sim"),
                            vehicle=build(type(sim.vehicle), flat, "vehicle", "recorded sim"))
        except _PARSE_ERRORS as exc:
            raise BagError(f"{run.path}: custom_data {CUSTOM}sim (recorded simulator "
                           f"settings) is invalid: {_short(exc)}") from None
    cond = None
    fdoc = _recorded_yaml(run, "field", "recorded field")
    if fdoc is not None:
        try:
            cond = field_from_dict(fdoc, f"{run.path} (recorded field)").conditions
        except _PARSE_ERRORS as exc:
            raise BagError(f"{run.path}: custom_data {CUSTOM}field (recorded field) is "
                           f"invalid: {_short(exc)}") from None
    return sim, cond


# ------------------------------------------------------------------------------ open loop


@dataclass
class OpenLoopResult:
    """Commands of the new parameters against the recorded ones, step by step."""

    t: np.ndarray  # (K,) s
    tip_y: np.ndarray  # (K,) m, tip position along the row at each step
    new: np.ndarray  # (K,) TrackCommand values of the replayed controller
    recorded: np.ndarray  # (K,) recorded command in force (-1: none yet)
    status: list[str]
    solve_ms: list[float]
    deadline_misses: int
    frames_used: int
    frames_skipped: int
    complete: bool
    # the bag's harvest log: each head as the recorded tip (odometry) passed it, d_lc against
    # the replayed controller's estimate of that head; true_d_lc_m where the bag has truth
    harvest: list[dict[str, Any]] = field(default_factory=list)

    def harvest_summary(self) -> dict[str, Any]:
        """Count, mean and max |d_lc| (m) of the harvest log, the off-centre count, and the
        max estimate error against the truth (m; None without truth)."""
        d = np.array([r["d_lc_m"] for r in self.harvest], dtype=float)
        err = [abs(r["d_lc_m"] - r["true_d_lc_m"]) for r in self.harvest
               if r.get("true_d_lc_m") is not None]
        return {"heads": len(d),
                "mean_abs_d_lc_m": float(np.abs(d).mean()) if len(d) else None,
                "max_abs_d_lc_m": float(np.abs(d).max()) if len(d) else None,
                "off_centre": sum(r["status"] != "ok" for r in self.harvest),
                "max_error_vs_truth_m": max(err) if err else None}

    @property
    def compared(self) -> np.ndarray:
        return self.recorded >= 0

    @property
    def differ(self) -> np.ndarray:
        return self.compared & (self.new != self.recorded)

    def segments(self) -> list[dict[str, Any]]:
        """Contiguous runs of differing steps: time span (s), tip y span (m), the commands."""
        out, d = [], self.differ
        k = 0
        while k < len(d):
            if not d[k]:
                k += 1
                continue
            j = k
            while j + 1 < len(d) and d[j + 1]:
                j += 1
            out.append({"t0_s": float(self.t[k]), "t1_s": float(self.t[j]),
                        "y0_m": float(self.tip_y[k]), "y1_m": float(self.tip_y[j]),
                        "steps": j - k + 1,
                        "recorded": sorted({TrackCommand(int(c)).name
                                            for c in self.recorded[k:j + 1]}),
                        "new": sorted({TrackCommand(int(c)).name for c in self.new[k:j + 1]})})
            k = j + 1
        return out

    def summary(self, recorded_solve_ms: dict[str, float | None] | None = None
                ) -> dict[str, Any]:
        n = int(self.compared.sum())
        rec = self.recorded[self.compared]
        return {"steps": len(self.t), "compared": n, "differ": int(self.differ.sum()),
                "differ_fraction": float(self.differ.sum() / n) if n else 0.0,
                "first_difference_s": (float(self.t[np.argmax(self.differ)])
                                       if self.differ.any() else None),
                "segments": self.segments(),
                "command_changes_new": command_changes(list(self.new)),
                "command_changes_recorded": command_changes(list(rec)),
                "solve_time_ms_new": summarise_times(self.solve_ms),
                "solve_time_ms_recorded": dict(recorded_solve_ms or {}),
                "deadline_misses_new": self.deadline_misses,
                "frames_used": self.frames_used, "frames_skipped": self.frames_skipped,
                "harvest": self.harvest_summary(), "harvest_log": self.harvest,
                "complete": self.complete}


def replay_open_loop(run: BagRun, cfg: ControllerConfig) -> OpenLoopResult:
    """Step a fresh controller with ``cfg`` through the recording (see the module doc)."""
    ctl = make_controller(cfg)
    dt = cfg.mpc.control_period_s
    d_h = cfg.vehicle.harvest_offset_m
    t_start = max(0.0, float(run.odom_t[0]))
    k0 = math.ceil((t_start - EPS_S) / dt)
    k_end = math.floor((float(run.odom_t[-1]) + EPS_S) / dt)
    ts, ys, new, rec, status = [], [], [], [], []
    fi, used, skipped = 0, 0, 0
    nf = len(run.det_t)
    harvest = HarvestLog(tolerance_m=0.010)
    records: list[HarvestRecord] = []
    oi = 0
    for k in range(k0, k_end + 1):
        t = k * dt
        pose = run.pose_at(t)
        if pose is None:
            continue
        last = None
        while fi < nf and run.det_t[fi] <= t + EPS_S:
            if last is not None:
                skipped += 1
            last = fi
            fi += 1
        det = None
        if last is not None:
            at = run.pose_at(float(run.det_t[last]))
            if at is None:
                skipped += 1
            else:
                det = Detections(float(run.det_t[last]), run.det_points[last], at)
                used += 1
        out = ctl.step(t, pose, det)
        heads = ctl.gate.accepted_heads()
        while oi < len(run.odom_t) and run.odom_t[oi] <= t + EPS_S:  # the recorded tip path
            o = run.odom[oi]
            tip = tip_position(Pose(float(o[0]), float(o[1]), float(o[2])), d_h)
            records += harvest.update(float(run.odom_t[oi]), tip, heads, out.status)
            heads = None
            oi += 1
        ts.append(t)
        ys.append(tip_position(pose, d_h)[1])
        new.append(int(out.command))
        r = run.command_at(t, 0.5 * dt)
        rec.append(-1 if r is None else r)
        status.append(out.status)
    covered = bool(ts) and ts[-1] + dt + EPS_S >= float(run.odom_t[-1])
    complete = covered and run.recorded_complete is not False
    return OpenLoopResult(np.array(ts), np.array(ys), np.array(new, dtype=int),
                          np.array(rec, dtype=int), status, list(ctl.stats.solve_ms),
                          ctl.stats.deadline_misses, used, skipped, complete,
                          harvest_rows(records, run, d_h))


def harvest_rows(records: list[HarvestRecord], run: BagRun, d_h: float
                 ) -> list[dict[str, Any]]:
    """The harvest records as JSON-ready rows; with the bag's truth (``sim/lettuce_truth``),
    each also gets the true head nearest its estimate (within 5 cm) and that head's true
    d_lc from the recorded tip path (odometry: the true pose in simulation)."""
    true_d = None
    if run.truth_heads is not None and len(run.truth_heads):
        tips = np.array([tip_position(Pose(*(float(v) for v in o)), d_h) for o in run.odom])
        true_d = d_lc(tips, run.truth_heads)
    rows = []
    for r in records:
        row: dict[str, Any] = {"head_id": r.head_id, "x_m": r.x_m, "y_m": r.y_m,
                               "d_lc_m": r.d_lc_m, "t_s": r.t_s, "status": r.status,
                               "controller_status": r.controller_status}
        if true_d is not None:
            gap = np.hypot(run.truth_heads[:, 0] - r.x_m, run.truth_heads[:, 1] - r.y_m)
            j = int(np.argmin(gap))
            ok = gap[j] <= 0.05 and math.isfinite(true_d[j])
            row["true_d_lc_m"] = float(true_d[j]) if ok else None
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- closed loop


@dataclass
class Reconstruction:
    """The row rebuilt from a bag."""

    field: Field
    tracks: int  # tracks alive at the end (confirmed or not)
    rejected_off_row: int  # confirmed tracks the row gate refused (kept as weeds)
    frames: int
    truth_error_m: float | None  # max distance of a reconstructed head to its true head
    truth_heads: int | None

    def summary(self) -> dict[str, Any]:
        return {"heads": len(self.field.lettuce), "off_row": len(self.field.weeds),
                "tracks": self.tracks, "frames": self.frames,
                "start": [float(v) for v in self.field.start],
                "truth_heads": self.truth_heads, "max_error_vs_truth_m": self.truth_error_m}


def reconstruct_row(run: BagRun, cfg: ControllerConfig,
                    conditions: Conditions | None = None, name: str | None = None
                    ) -> Reconstruction:
    """Heads in the field frame from every detection frame + odometry, merged by HeadTracker
    (``cfg.tracking``), split into row heads and off-row plants by RowGate (``cfg.row_gate``).
    Raises BagError when no head is confirmed."""
    tracker = HeadTracker(cfg.tracking)
    win, geo = cfg.window, cfg.vehicle
    frames = 0
    for t, pts in zip(run.det_t, run.det_points, strict=True):
        pose = run.pose_at(float(t))
        if pose is None:
            continue
        frames += 1

        def in_view(points_field: np.ndarray, at: Pose = pose) -> np.ndarray:
            return win.contains(field_to_vehicle(points_field, at), geo)

        tracker.update(float(t), pts, pose, in_view)
    confirmed = tracker.confirmed()
    if not confirmed:
        raise BagError(f"{run.path}: no head was seen in at least {cfg.tracking.confirm_hits} "
                       f"frames ({frames} frames with odometry); cannot reconstruct the row")
    start = Pose(*(float(v) for v in run.odom[0]))
    tip0 = tip_position(start, geo.harvest_offset_m)
    gate = RowGate(cfg.row_gate)
    heads = gate.select(confirmed, tip0[0])
    ids = {t.id for t in heads}
    off = [t for t in confirmed if t.id not in ids]
    lettuce = np.array([(t.x, t.y) for t in heads], dtype=float).reshape(-1, 2)
    weeds = np.array([(t.x, t.y) for t in off], dtype=float).reshape(-1, 2)
    err = None
    n_truth = None
    if run.truth_heads is not None and len(run.truth_heads):
        n_truth = len(run.truth_heads)
        dist = np.hypot(lettuce[:, None, 0] - run.truth_heads[None, :, 0],
                        lettuce[:, None, 1] - run.truth_heads[None, :, 1])
        err = float(dist.min(axis=1).max()) if len(lettuce) else None
    fld = Field(lettuce=lettuce[np.argsort(lettuce[:, 1], kind="stable")], weeds=weeds,
                start=start, conditions=conditions or Conditions(),
                name=name or f"{run.path.name}-reconstructed")
    return Reconstruction(fld, len(tracker.tracks), len(off), frames, err, n_truth)


@dataclass
class ClosedLoopResult:
    """The new parameters re-simulated on the reconstructed row, against the recorded run."""

    reconstruction: Reconstruction
    recorded: dict[str, Any]  # run_metrics of the recording on the reconstructed heads
    resim: dict[str, Any]  # metrics of the re-simulation (simulate's)
    recorded_tips: np.ndarray
    resim_tips: np.ndarray
    complete: bool
    notes: list[str]

    def summary(self) -> dict[str, Any]:
        rec, new = self.recorded, self.resim
        dd = [None if a is None or b is None else b - a
              for a, b in zip(rec["d_lc"], new["d_lc"], strict=True)]
        finite = [abs(v) for v in dd if v is not None]
        return {"reconstruction": self.reconstruction.summary(),
                "recorded": _brief(rec), "resim": _brief(new),
                "d_lc_change_max_m": max(finite) if finite else None,
                "complete": self.complete, "notes": self.notes}


def _brief(m: dict[str, Any]) -> dict[str, Any]:
    keys = ("heads", "heads_reached", "max_abs_d_lc", "mean_abs_d_lc", "within_10mm",
            "command_changes", "track_toggles", "steps", "d_lc", "end_reason", "complete",
            "reason")
    return {k: m[k] for k in keys if k in m}


def recorded_metrics(run: BagRun, heads: np.ndarray, cfg: ControllerConfig) -> tuple[
        dict[str, Any], np.ndarray]:
    """run_metrics of the recording: odometry tip path against ``heads``, recorded commands
    and (diagnostics) solve times."""
    d_h = cfg.vehicle.harvest_offset_m
    tips = np.array([tip_position(Pose(*p), d_h) for p in run.odom]).reshape(-1, 2)
    cmds = [] if run.cmd is None else [int(c) for c in run.cmd]
    steps = len(cmds) if cmds else len(run.odom_t)
    m = run_metrics(tips, heads, cmds, [], steps, run.duration_s, 0.0)
    m["solve_time_ms"] = run.recorded_solve_ms()
    return m, tips


def replay_closed_loop(run: BagRun, cfg: ControllerConfig,
                       reconstruction: Reconstruction | None = None,
                       sim: SimConfig | None = None) -> ClosedLoopResult:
    """Re-simulate ``cfg`` on the reconstructed row and compare with the recorded run."""
    from ..sim.runner import simulate

    notes: list[str] = []
    rec_sim, cond = recorded_sim(run)
    if cond is None:
        notes.append("no recorded field conditions: re-simulated with an ideal camera, no "
                     "slip and no actuator latency")
    if CUSTOM + "sim" not in run.custom:
        notes.append("no recorded simulator settings: seed 0, ideal camera, the controller's "
                     "vehicle geometry as the true plant")
        rec_sim = SimConfig(sim=rec_sim.sim, vehicle=cfg.vehicle)
    sim = sim or rec_sim
    recon = reconstruction or reconstruct_row(run, cfg, cond)
    rec, rec_tips = recorded_metrics(run, recon.field.lettuce, cfg)
    res = simulate(recon.field, cfg, sim)
    complete = bool(res.log.complete) and run.recorded_complete is not False
    if run.recorded_complete is False:
        why = run.custom.get(CUSTOM + "reason") or run.custom.get(CUSTOM + "end_reason", "?")
        notes.append(f"the recorded run is marked incomplete ({why})")
    if not res.log.complete:
        notes.append(f"the re-simulation did not complete ({res.log.reason}; end "
                     f"{res.log.end_reason})")
    tips = np.asarray(res.log.tip, dtype=float).reshape(-1, 2)
    return ClosedLoopResult(recon, rec, res.metrics, rec_tips, tips, complete, notes)


# ------------------------------------------------------------------------------ the tool


@dataclass
class ReplayReport:
    """Everything ``lettuce-harvester replay`` prints or saves."""

    bag: Path
    params_source: str
    config: ControllerConfig
    open_loop: OpenLoopResult | None = None
    closed_loop: ClosedLoopResult | None = None
    recorded_solve_ms: dict[str, float | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    read_counts: dict[str, int] = field(default_factory=dict)  # BagRun.read_counts
    recorded_reason: str | None = None  # the recording's reason when marked incomplete

    @property
    def complete(self) -> bool:
        parts = [p.complete for p in (self.open_loop, self.closed_loop) if p is not None]
        return bool(parts) and all(parts)

    def to_dict(self) -> dict[str, Any]:
        return {"bag": str(self.bag), "params": self.params_source,
                "open_loop": None if self.open_loop is None else
                self.open_loop.summary(self.recorded_solve_ms),
                "closed_loop": None if self.closed_loop is None else self.closed_loop.summary(),
                "complete": self.complete, "reason": self.reason,
                "read_counts": self.read_counts, "notes": self.notes}

    @property
    def reason(self) -> str:
        """Why the replay is not complete ("" when it is): the recording is marked incomplete
        (``recorded_incomplete:<its reason>``), the re-simulation did not harvest the
        reconstructed row (``resim:<reason>``), or the open loop does not cover the
        recording (``open_loop_partial``)."""
        if self.complete:
            return ""
        if self.recorded_reason is not None:
            return f"recorded_incomplete:{self.recorded_reason}"
        cl = self.closed_loop
        if cl is not None and not cl.complete:
            return f"resim:{cl.resim.get('reason') or cl.resim.get('end_reason', '?')}"
        if self.open_loop is not None and not self.open_loop.complete:
            return "open_loop_partial"
        return "nothing_replayed"


def replay(bag: str | Path, params_file: str | Path | None = None,
           overrides: list[str] | None = None, mode: str = "both") -> ReplayReport:
    """Open and/or closed loop replay of ``bag`` with the given parameters (see module doc)."""
    if mode not in ("open", "closed", "both"):
        raise ValueError(f"mode {mode!r} must be open, closed or both")
    run = load_bag_run(bag, need_commands=mode in ("open", "both"))
    cfg, src = replay_config(run, params_file, overrides)
    rep = ReplayReport(Path(bag), src, cfg, recorded_solve_ms=run.recorded_solve_ms(),
                       notes=list(run.notes), read_counts=dict(run.read_counts))
    if run.recorded_complete is False:
        rep.recorded_reason = (run.custom.get(CUSTOM + "reason")
                               or run.custom.get(CUSTOM + "end_reason") or "unknown")
        rep.notes.append("the recorded run is marked incomplete "
                         f"({rep.recorded_reason}): results cover a partial run")
    if mode in ("open", "both"):
        rep.open_loop = replay_open_loop(run, cfg)
    if mode in ("closed", "both"):
        rep.closed_loop = replay_closed_loop(run, cfg)
    return rep


def format_report(rep: ReplayReport) -> str:
    """Human-readable summary (mm and s)."""
    lines = [f"bag: {rep.bag}  params: {rep.params_source}"]
    if rep.open_loop is not None:
        s = rep.open_loop.summary(rep.recorded_solve_ms)
        lines.append(f"open loop: {s['steps']} steps, {s['differ']} of {s['compared']} commands "
                     f"differ ({100 * s['differ_fraction']:.1f} %), command changes "
                     f"{s['command_changes_recorded']} recorded -> {s['command_changes_new']} "
                     f"new; frames used {s['frames_used']}, skipped {s['frames_skipped']}")
        sn, sr = s["solve_time_ms_new"], s["solve_time_ms_recorded"]

        def ms3(d: dict[str, Any]) -> str:
            return "/".join("-" if d.get(k) is None else f"{d[k]:.2f}"
                            for k in ("p50", "p99", "max"))

        lines.append(f"  solve ms p50/p99/max: new {ms3(sn)}, recorded {ms3(sr)}; deadline "
                     f"misses new {s['deadline_misses_new']}")
        for seg in s["segments"][:10]:
            lines.append(f"  differ t {seg['t0_s']:.2f}-{seg['t1_s']:.2f} s, tip y "
                         f"{seg['y0_m']:.3f}-{seg['y1_m']:.3f} m: recorded "
                         f"{'/'.join(seg['recorded'])} new {'/'.join(seg['new'])}")
        if len(s["segments"]) > 10:
            lines.append(f"  ... {len(s['segments']) - 10} more segments (see --json)")
        lines += harvest_lines(rep.open_loop)
    if rep.closed_loop is not None:
        c = rep.closed_loop.summary()
        r = c["reconstruction"]
        err = r["max_error_vs_truth_m"]
        lines.append(f"reconstructed row: {r['heads']} heads, {r['off_row']} off-row plants "
                     f"from {r['frames']} frames" + (
                         f" (truth {r['truth_heads']} heads, max error {1000 * err:.2f} mm)"
                         if err is not None else ""))

        def mm(v: float | None) -> str:
            return "-" if v is None else f"{1000 * v:.1f}"

        lines.append("  (both d_lc against the reconstructed row, so they compare like for like)")
        for label, m in (("recorded", c["recorded"]), ("re-sim", c["resim"])):
            lines.append(f"  {label:8s} heads {m['heads_reached']}/{m['heads']}  max |d_lc| "
                         f"{mm(m['max_abs_d_lc'])} mm  mean {mm(m['mean_abs_d_lc'])} mm  "
                         f"command changes {m['command_changes']}")
        lines.append(f"  max per-head d_lc change {mm(c['d_lc_change_max_m'])} mm")
        lines += [f"  note: {n}" for n in c["notes"]]
    lines += [f"note: {n}" for n in rep.notes]
    lines.append("complete" if rep.complete else "INCOMPLETE: results cover a partial run")
    return "\n".join(lines)


def harvest_lines(ol: OpenLoopResult, limit: int = 40) -> list[str]:
    """The bag's harvest log as text: a summary line, then one line per head (mm)."""
    h = ol.harvest_summary()
    if not h["heads"]:
        return ["harvest log: no head passed by the recorded tip"]
    err = h["max_error_vs_truth_m"]
    out = [f"harvest log (recorded tip, replayed head estimates): {h['heads']} heads, "
           f"|d_lc| mean {1000 * h['mean_abs_d_lc_m']:.1f} max {1000 * h['max_abs_d_lc_m']:.1f}"
           f" mm, {h['off_centre']} off centre" + (
               f"; estimate vs true d_lc max {1000 * err:.1f} mm" if err is not None else "")]
    for r in ol.harvest[:limit]:
        true = r.get("true_d_lc_m")
        out.append(f"  head {r['head_id']:4d}  x {r['x_m']:7.3f} y {r['y_m']:7.3f} m  t "
                   f"{r['t_s']:7.2f} s  d_lc {1000 * r['d_lc_m']:+6.1f} mm" + (
                       f" (true {1000 * true:+6.1f})" if true is not None else "")
                   + f"  {r['status']}")
    if len(ol.harvest) > limit:
        out.append(f"  ... {len(ol.harvest) - limit} more heads (see --json)")
    return out


def output_names(mode: str) -> list[str]:
    """The files :func:`write_outputs` writes for a replay in ``mode``."""
    names = ["replay.json"]
    if mode in ("open", "both"):
        names.append("commands.png")
    if mode in ("closed", "both"):
        names += ["trajectory.png", "d_lc.png"]
    return names


def write_outputs(rep: ReplayReport, out: Path) -> list[Path]:
    """replay.json and plots (commands over time, tip paths, d_lc per head) into ``out``
    (created if needed), each written atomically."""
    from .outputs import atomic_path, write_text
    from .plots import _plt, plot_trajectory

    out.mkdir(parents=True, exist_ok=True)
    files = [write_text(out / "replay.json", json.dumps(rep.to_dict(), indent=2))]
    plt = _plt()
    if rep.open_loop is not None:
        ol = rep.open_loop
        fig, ax = plt.subplots(figsize=(9, 3))
        mask = ol.compared
        ax.step(ol.t[mask], ol.recorded[mask], where="post", label="recorded", lw=1.5)
        ax.step(ol.t, ol.new + 0.05, where="post", label="replayed", lw=1.0)
        d = ol.differ
        ax.plot(ol.t[d], ol.new[d] + 0.05, "rx", ms=4, label="differs")
        ax.set_yticks([0, 1, 2, 3], ["STOP", "LEFT", "STRAIGHT", "RIGHT"])
        ax.set_xlabel("t (s)")
        ax.legend(loc="upper right", fontsize=7)
        fig.tight_layout()
        with atomic_path(out / "commands.png") as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        files.append(out / "commands.png")
    if rep.closed_loop is not None:
        cl = rep.closed_loop
        with atomic_path(out / "trajectory.png") as tmp:
            plot_trajectory(tmp, cl.reconstruction.field,
                            {"recorded": cl.recorded_tips, "re-sim": cl.resim_tips})
        files.append(out / "trajectory.png")
        fig, ax = plt.subplots(figsize=(6, 3))
        heads = cl.reconstruction.field.lettuce
        for label, tips in (("recorded", cl.recorded_tips), ("re-sim", cl.resim_tips)):
            ax.plot(heads[:, 1], 1000 * d_lc(tips, heads), "o-", ms=3, label=label)
        ax.set_xlabel("head y (m)")
        ax.set_ylabel("d_lc (mm)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        with atomic_path(out / "d_lc.png") as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        files.append(out / "d_lc.png")
    return files
