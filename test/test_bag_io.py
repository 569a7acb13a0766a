"""rosbag2 I/O (tools/bag_io.py): real bags recorded by ROS 2 tools read correctly with both
storage plugins, and every kind of unusable bag is refused with an error naming the problem."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbag tools need the optional extra 'bag' (rosbags)")

from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.tools.bag_io import (
    BagWriter,
    CorruptBagError,
    CountMismatchError,
    MissingTopicsError,
    NotABagError,
    StampOrderError,
    TopicTypeError,
    inspect_bag,
    quaternion_yaw,
    read_topics,
    resolve_topics,
    sqlite_row_counts,
)
from lettuce_harvester.tools.bag_record import TYPES, Msgs

DATA = Path("/work/shared/data/rosbag2")
STORAGES = ["mcap", "sqlite3"]
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} (real ROS 2 bags) absent")


@needs_data
@pytest.mark.parametrize("storage", STORAGES)
def test_real_cdr_bag_reads_all_messages(storage: str) -> None:
    """The cdr_test bags written by ros2 bag (both storage plugins) yield all 7 messages with
    the values rosbag2's own test wrote (int32_value 123), in log-time order."""
    bag = DATA / f"cdr_test_{storage}"
    summary = inspect_bag(bag)
    assert summary.storage == storage
    assert summary.declared_total == summary.read_total == 7
    assert {t: i.read for t, i in summary.topics.items()} == {"/array_topic": 4,
                                                             "/test_topic": 3}
    got = read_topics(bag, {"test_topic": "test_msgs/msg/BasicTypes",
                            "array_topic": "test_msgs/msg/Arrays"})
    basic = got.messages["test_topic"]
    assert len(basic) == 3 and len(got.messages["array_topic"]) == 4
    assert all(m.int32_value == 123 for _, m in basic)
    times = [t for t, _ in basic]
    assert times == sorted(times) and times[0] == 1586406456763032325


@needs_data
@pytest.mark.parametrize("storage", STORAGES)
def test_talker_bag_count_mismatch_is_reported(storage: str) -> None:
    """The talker bags declare 20 messages (sqlite3 table holds them too) but rosbags yields
    none: the error says so per topic instead of returning an empty run."""
    bag = DATA / f"talker_{storage}"
    with pytest.raises(CountMismatchError) as exc:
        inspect_bag(bag)
    msg = str(exc.value)
    assert "/topic: metadata declares 10, storage yielded 0" in msg
    assert "0 of 20 messages readable" in msg
    if storage == "sqlite3":
        assert "sqlite3 table holds 10" in msg
        assert sqlite_row_counts(bag) == {"/topic": 10, "/rosout": 10, "/parameter_events": 0}
    with pytest.raises(CountMismatchError):
        read_topics(bag, {"topic": "std_msgs/msg/String"})


@needs_data
@pytest.mark.parametrize("storage", STORAGES)
def test_missing_topics_are_named(storage: str) -> None:
    """A real bag without the replay topics: the error names every missing topic and what the
    bag has."""
    with pytest.raises(MissingTopicsError) as exc:
        read_topics(DATA / f"cdr_test_{storage}", {"lettuce/detections": TYPES[
            "lettuce/detections"], "odom": TYPES["odom"], "test_topic":
            "test_msgs/msg/BasicTypes"})
    assert exc.value.missing == ["lettuce/detections", "odom"]
    assert "missing topic(s) lettuce/detections, odom" in str(exc.value)
    assert "/array_topic (test_msgs/msg/Arrays)" in str(exc.value)


def test_not_a_bag(tmp_path: Path) -> None:
    """A missing path, a folder without metadata.yaml and a stray file are not bags."""
    with pytest.raises(NotABagError, match="no such file"):
        inspect_bag(tmp_path / "nope")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(NotABagError, match=r"no metadata\.yaml"):
        inspect_bag(tmp_path)
    with pytest.raises(NotABagError, match="not a rosbag2"):
        inspect_bag(tmp_path / "notes.txt")


def _write_odom_bag(path: Path, stamps_s: list[float], storage: str = "mcap") -> None:
    m = Msgs()
    with BagWriter(path, storage) as w:
        w.add("odom", TYPES["odom"])
        w.add("lettuce/detections", TYPES["lettuce/detections"])
        for i, t in enumerate(stamps_s):
            ns = 1_000_000_000 + round(t * 1e9)
            w.write("odom", 1_000_000_000 + i * 1000, m.odometry(ns, Pose(0.1 * i, 0.2, 0.3),
                                                                 0.06, 0.0))
            w.write("lettuce/detections", 1_000_000_000 + i * 1000,
                    m.pose_array(ns, np.array([[0.01 * i, 1.0]])))


@pytest.mark.parametrize("storage", STORAGES)
def test_round_trip_and_truncation(tmp_path: Path, storage: str) -> None:
    """What BagWriter writes reads back exactly: REP-103 on the wire (X = core y, Y = -core x,
    yaw = theta), stamps to the nanosecond; the same bag cut in half raises CorruptBagError
    instead of returning the first half."""
    bag = tmp_path / "bag"
    _write_odom_bag(bag, [0.0, 0.04, 0.08, 0.12], storage)
    got = read_topics(bag, {"odom": TYPES["odom"], "lettuce/detections":
                            TYPES["lettuce/detections"]}, stamped=["odom"])
    odom = [m for _, m in got.messages["odom"]]
    assert [o.pose.pose.position.y for o in odom] == pytest.approx([0.0, -0.1, -0.2, -0.3])
    assert all(o.pose.pose.position.x == 0.2 for o in odom)
    o = odom[2].pose.pose.orientation
    assert quaternion_yaw(o.x, o.y, o.z, o.w) == pytest.approx(0.3, abs=1e-15)
    assert odom[1].header.stamp.sec == 1 and odom[1].header.stamp.nanosec == 40_000_000
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    dets = [m for _, m in got.messages["lettuce/detections"]]
    assert (dets[3].poses[0].position.x, dets[3].poses[0].position.y) == (1.0, -0.03)
    assert dets[0].header.frame_id == "base_link"
    data_file = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CorruptBagError, match="truncated or corrupt"):
        read_topics(bag, {"odom": TYPES["odom"]})


def test_corrupt_copy_of_real_bag(tmp_path: Path) -> None:
    """A copy of a real ROS 2 MCAP bag with its data zeroed in the middle is refused."""
    if not DATA.is_dir():
        pytest.skip(f"{DATA} absent")
    dst = tmp_path / "cdr"
    shutil.copytree(DATA / "cdr_test_mcap", dst)
    f = dst / "cdr_test_0.mcap"
    f.chmod(0o644)
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 3: len(raw) // 3 + 200] = bytes(200)
    f.write_bytes(bytes(raw))
    with pytest.raises((CorruptBagError, TopicTypeError, CountMismatchError)):
        read_topics(dst, {"test_topic": "test_msgs/msg/BasicTypes",
                          "array_topic": "test_msgs/msg/Arrays"})


def test_non_monotonic_stamps(tmp_path: Path) -> None:
    """Header stamps going backwards on a stamped topic raise StampOrderError naming the
    topic and both times; the same topic unchecked reads fine."""
    bag = tmp_path / "bag"
    _write_odom_bag(bag, [0.0, 0.04, 0.02, 0.06])
    with pytest.raises(StampOrderError) as exc:
        read_topics(bag, {"odom": TYPES["odom"]}, stamped=["odom"])
    assert "/odom" in str(exc.value) and "message 3" in str(exc.value)
    assert len(read_topics(bag, {"odom": TYPES["odom"]}).messages["odom"]) == 4


def test_wrong_and_undecodable_types(tmp_path: Path) -> None:
    """A needed topic with another type, and a connection whose bytes do not decode as its
    type, raise TopicTypeError naming the topic."""
    from lettuce_harvester.tools.bag_io import typestore

    bag = tmp_path / "bag"
    ts = typestore()
    with BagWriter(bag) as w:
        w.add("odom", "std_msgs/msg/String")
        w.write("odom", 1, ts.types["std_msgs/msg/String"](data="hello"))
        w.add("lettuce/detections", TYPES["lettuce/detections"])
        w._writer.write(w._conns["/lettuce/detections"], 2, b"\x00\x01\x00\x00garbage")
    with pytest.raises(TopicTypeError, match="/odom has type std_msgs/msg/String, expected "
                       "nav_msgs/msg/Odometry"):
        read_topics(bag, {"odom": TYPES["odom"]})
    with pytest.raises(TopicTypeError, match="cannot decode message 1 on /lettuce/detections"):
        read_topics(bag, {"lettuce/detections": TYPES["lettuce/detections"]})


def test_namespaced_topics_resolve() -> None:
    """Relative names match a pushed namespace; two namespaces for one name are refused."""
    got, missing = resolve_topics(["odom", "track_command"], ["/h1/odom", "/h1/track_command",
                                                              "/rosout"])
    assert got == {"odom": "/h1/odom", "track_command": "/h1/track_command"} and not missing
    with pytest.raises(ValueError, match="ambiguous"):
        resolve_topics(["odom"], ["/h1/odom", "/h2/odom"])


def test_writer_refuses_existing_path(tmp_path: Path) -> None:
    """A bag is written into a new folder only (the rosbags Writer rule, with our message)."""
    from lettuce_harvester.tools.bag_io import BagError

    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path)
