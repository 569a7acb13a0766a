"""Issue 12, runs and their outputs: a run that did not do what was asked is never reported as
complete, the CLI says so with a non-zero exit, bad input exits 2 before anything runs, and no
output is silently overwritten."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.params import ParamError
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.field import Field
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import paper
from lettuce_harvester.tools.cli import main


def _short(start: Pose | None = None, n: int = 3) -> Field:
    f = paper()
    return Field(lettuce=f.lettuce[:n], start=start or f.start, name="short")


# ------------------------------------------------------------------ item 1: complete runs


def test_unconfirmed_heads_end_of_row_is_not_complete(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    """``--set tracking.confirm_hits=1000``: no head is ever confirmed, the controller stops
    at 'end of row' with 4 of 10 heads reached: complete false, reason heads_unreached, exit 1
    and a message on stderr."""
    assert main(["simulate", "--set", "tracking.confirm_hits=1000", "--json"]) == 1
    cap = capsys.readouterr()
    m = json.loads(cap.out)
    assert m["complete"] is False and m["reason"] == "heads_unreached"
    assert m["end_reason"] == "end_of_row" and m["heads_reached"] < m["heads"]
    assert "did not complete: heads_unreached" in cap.err and "of 10 heads" in cap.err


def test_start_past_every_head_is_not_complete() -> None:
    """A start past all heads (and past the row's end) gives 0 steps: no_steps; a start past
    the heads but before the row's end drives blind to 'end of row': heads_unreached."""
    f = paper()
    y_last = float(f.lettuce[:, 1].max())
    cfg = load_controller_config()
    res = simulate(Field(lettuce=f.lettuce, start=Pose(f.start.x, y_last + 5.0, 0.0)), cfg)
    assert res.log.steps == 0
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "no_steps")
    d_h = SimConfig().vehicle.harvest_offset_m
    res = simulate(Field(lettuce=f.lettuce, start=Pose(f.start.x, y_last - d_h + 0.1, 0.0)),
                   cfg)
    assert res.metrics["heads_reached"] == 0
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "heads_unreached")


def test_controller_stop_on_invalid_pose_is_not_complete() -> None:
    """A pose the controller refuses (theta beyond +-90 deg) makes it STOP at once: that is
    ``stopped:invalid_pose``, not a finished row."""
    res = simulate(_short(Pose(0.3, -1.35, 0.6 * math.pi)), load_controller_config())
    assert res.log.end_reason == "invalid_pose"
    assert (res.metrics["complete"], res.metrics["reason"]) == (False, "stopped:invalid_pose")


def test_harvested_row_is_complete() -> None:
    """The README quick start harvests every head: complete, no reason, exit 0."""
    res = simulate(_short(), load_controller_config(), SimConfig())
    assert res.metrics["complete"] is True and res.metrics["reason"] == ""
    assert res.metrics["heads_reached"] == 3
    assert main(["simulate", "--scenario", "paper"]) == 0


def test_compare_with_an_unharvested_row_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    """compare says which controllers did not complete and exits 1."""
    assert main(["compare", "--set", "tracking.confirm_hits=1000", "--json"]) == 1
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert all(not m["complete"] and m["reason"] == "heads_unreached" for m in doc.values())
    assert "mpc: run did not complete" in cap.err


# ------------------------------------------------------ item 8: compare names what it ran


@pytest.mark.parametrize("key", ["mpc.policy=onoff", "mpc.solver=neighbourhood",
                                 " mpc.switch_penalty = 0.3"])
def test_compare_refuses_overriding_what_it_sets_itself(
        key: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``compare --set mpc.policy=onoff`` would print four rows named after four controllers
    that all ran the same on-off law: refused (exit 2) before any run, naming the key."""
    assert main(["compare", "--set", key, "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and key.partition("=")[0].strip() in cap.err
    assert "compare sets this itself" in cap.err


# --------------------------------------------------------- item 9: output paths, --force


@pytest.fixture
def no_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a simulation starts: the refusal must come before the run."""
    import lettuce_harvester.sim.runner as runner

    def boom(*a: object, **k: object) -> None:
        raise AssertionError("the run started before the output path was checked")

    monkeypatch.setattr(runner, "simulate", boom)


def _bad_paths(tmp: Path) -> dict[str, Path]:
    f = tmp / "a_file"
    f.write_text("x")
    return {"is_file": f, "under_file": f / "sub"}


@pytest.mark.parametrize("cmd", ["simulate", "compare"])
@pytest.mark.parametrize("kind", ["is_file", "under_file"])
def test_unusable_out_exits_2_before_the_run(cmd: str, kind: str, tmp_path: Path, no_run: None,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = _bad_paths(tmp_path)[kind]
    assert main([cmd, "--scenario", "paper", "--out", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(path) in err and "Traceback" not in err


@pytest.mark.parametrize("kind", ["is_file", "under_file", "exists"])
def test_unusable_bag_path_exits_2_before_the_run(kind: str, tmp_path: Path, no_run: None,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("rosbags")
    paths = _bad_paths(tmp_path)
    paths["exists"] = tmp_path
    path = paths[kind]
    assert main(["simulate", "--bag", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--bag" in err and str(path) in err


def test_out_refuses_to_replace_outputs_unless_force(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """An existing metrics.json (or trajectory.png) in --out is refused, naming it, before the
    run; --force replaces them (atomically: no temporary files are left)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    argv = ["simulate", "--field", str(_short_file(tmp_path)), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(out / "metrics.json") in err and "--force" in err
    assert (out / "metrics.json").read_text() == "{}"
    assert main([*argv, "--force"]) == 0
    assert json.loads((out / "metrics.json").read_text())["heads"] == 3
    assert sorted(p.name for p in out.iterdir()) == ["d_lc_hist_mpc.png", "metrics.json",
                                                     "trajectory.png"]
    assert main(argv) == 2  # trajectory.png and the histogram exist now too
    assert "trajectory.png" in capsys.readouterr().err


def _short_file(tmp: Path) -> Path:
    from lettuce_harvester.sim.field import save_field

    path = tmp / "short.yaml"
    save_field(_short(), path)
    return path


def test_detect_overlays_of_same_named_images_do_not_overwrite(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """a/x.jpg and b/x.png both produce an overlay (x_heads.png, x_heads-2.png, named in the
    JSON); an existing overlay is refused unless --force; --out that is a file exits 2."""
    cv2 = pytest.importorskip("cv2")
    img = np.full((480, 640, 3), 90, np.uint8)
    cv2.circle(img, (320, 240), 40, (40, 200, 40), -1)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    cv2.imwrite(str(tmp_path / "a" / "x.jpg"), img)
    cv2.imwrite(str(tmp_path / "b" / "x.png"), img)
    out = tmp_path / "out"
    argv = ["detect", str(tmp_path / "a" / "x.jpg"), str(tmp_path / "b" / "x.png"),
            "--out", str(out), "--json"]
    assert main(argv) == 0
    recs = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["overlay"] for r in recs] == [str(out / "x_heads.png"), str(out / "x_heads-2.png")]
    assert sorted(p.name for p in out.iterdir()) == ["x_heads-2.png", "x_heads.png"]
    assert main(argv) == 2
    assert str(out / "x_heads.png") in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0
    capsys.readouterr()
    assert main(["detect", str(tmp_path / "a" / "x.jpg"), "--out", str(tmp_path / "a" / "x.jpg")
                 ]) == 2
    assert "is a file" in capsys.readouterr().err


# ------------------------------------------------------------- items 2-4: tune


def _tune(argv: list[str]) -> int:
    pytest.importorskip("rosbags")
    return main(["tune", *argv])


@pytest.mark.parametrize("grid, extra", [
    ("mpc.switch_penalty=5,10", ["--max-dlc", "1"]),  # feasible d_lc impossible
    ("tracking.confirm_hits=1000,999", []),  # runs that reach 4 of 10 heads
])
def test_tune_without_a_feasible_point_writes_no_best(
        grid: str, extra: list[str], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """No complete point within --max-dlc: exit 1, best null, complete false with a reason,
    no best_params.yaml; a best_params.yaml left by an earlier sweep is moved aside (--force
    is needed to reuse the folder), so no stale file passes for this sweep's result."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "best_params.yaml").write_text("old: true\n")
    argv = ["--scenario", "paper", "--grid", grid, *extra, "--out", str(out), "--json"]
    assert _tune(argv) == 2  # occupied folder: refused before any run
    assert "best_params.yaml" in capsys.readouterr().err
    assert _tune([*argv, "--force"]) == 1
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["best"] is None and doc["feasible"] == []
    assert doc["complete"] is False and doc["reason"] == "no_feasible_point"
    assert not (out / "best_params.yaml").exists()
    assert (out / "best_params.yaml.stale").read_text() == "old: true\n"
    assert "no feasible point" in cap.err and "best_params.yaml.stale" in cap.err
    assert json.loads((out / "results.json").read_text())["best"] is None
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files


def test_tune_run_limit_is_checked_before_anything_is_allocated(
        capsys: pytest.CaptureFixture[str]) -> None:
    """600,000 runs (600 x 1000 points x 1 row) are refused at once (exit 2, naming
    --max-runs); the limit can be raised on purpose."""
    import time

    a = ",".join(f"{0.001 * i:.3f}" for i in range(600))
    b = ",".join(str(1 + i % 30) for i in range(1000))
    t0 = time.perf_counter()
    assert _tune(["--scenario", "paper", "--grid", f"mpc.switch_penalty={a}",
                  "--grid", f"mpc.horizon_steps={b}"]) == 2
    assert time.perf_counter() - t0 < 2.0
    err = capsys.readouterr().err
    assert "600000 runs" in err and "--max-runs 10000" in err
    assert _tune(["--scenario", "paper", "--scenario", "paper", "--grid",
                  "mpc.switch_penalty=0.1,0.2", "--max-runs", "3"]) == 2
    assert "4 runs (2 points x 2 rows)" in capsys.readouterr().err
    with pytest.raises(ParamError, match="exceed --max-runs"):
        from lettuce_harvester.tools.tune import TuneRow, sweep

        sweep([TuneRow("p", paper(), SimConfig(), "scenario paper")], load_controller_config(),
              {"mpc.switch_penalty": [0.1, 0.2]}, max_runs=1)


def test_tune_unreachable_scheduler_is_a_quick_clear_error(
        capsys: pytest.CaptureFixture[str]) -> None:
    """``--scheduler tcp://127.0.0.1:1``: exit 2 within a few seconds, naming the scheduler."""
    import time

    pytest.importorskip("dask.distributed")
    t0 = time.perf_counter()
    assert _tune(["--scenario", "paper", "--grid", "mpc.switch_penalty=0.1",
                  "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert "tcp://127.0.0.1:1" in err and "cannot connect" in err and "Traceback" not in err


def test_tune_out_that_is_a_file_exits_2(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    f = _bad_paths(tmp_path)["is_file"]
    assert _tune(["--scenario", "paper", "--grid", "mpc.switch_penalty=0.1", "--out", str(f)]
                 ) == 2
    assert "--out" in capsys.readouterr().err


# ------------------------------------------------- items 5-7, 9: recording and replaying bags


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3-head run recorded by simulate's recorder (deterministic solver budget)."""
    pytest.importorskip("rosbags")
    from lettuce_harvester.tools.bag_record import record_run

    cfg = load_controller_config(None, "mpc", ["mpc.time_budget_s=1.0"])
    res = simulate(_short(), cfg, keep_outputs=True)
    assert res.log.complete
    path = tmp_path_factory.mktemp("bags") / "short"
    record_run(path, res)
    return path


def _with_custom(src: Path, dst: Path, **changes: str | None) -> Path:
    """A copy of bag ``src`` whose custom_data keys (without the lettuce_harvester. prefix)
    are set, or removed where the value is None."""
    import shutil

    import yaml

    shutil.copytree(src, dst)
    meta = dst / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    custom = doc["rosbag2_bagfile_information"]["custom_data"]
    for k, v in changes.items():
        if v is None:
            custom.pop("lettuce_harvester." + k, None)
        else:
            custom["lettuce_harvester." + k] = v
    meta.write_text(yaml.safe_dump(doc))
    return dst


def _rewrite(src: Path, dst: Path, edit: object = None, command_times: object = None) -> Path:
    """A copy of bag ``src`` written message by message: ``edit(topic, msg)`` may change a
    message in place; ``command_times(list of log times)`` gives the log times with which
    track_command messages are stored (in their original order)."""
    from lettuce_harvester.tools.bag_io import BagWriter, read_topics
    from lettuce_harvester.tools.bag_record import TYPES

    topics = {t: TYPES[t] for t in ("odom", "lettuce/detections", "track_command",
                                     "tracks/state", "diagnostics", "sim/lettuce_truth")}
    bm = read_topics(src, topics)
    with BagWriter(dst) as w:
        for k, v in bm.custom.items():
            w.set_custom(k, v)
        for t in topics:
            w.add(t, topics[t])
        for t in topics:
            items = bm.messages[t]
            times = [tn for tn, _ in items]
            if t == "track_command" and command_times is not None:
                times = command_times(times)
            for tn, (_, msg) in zip(times, items, strict=True):
                if edit is not None:
                    edit(t, msg)
                w.write(t, tn, msg)
    return dst


def _replay(argv: list[str]) -> int:
    return main(["replay", *argv])


def test_interrupted_run_records_no_bag_and_stops_at_once(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C during ``simulate --bag``'s run: the run ends, nothing is recorded (the old code
    went on to regenerate and verify every frame before writing a bag of the partial run),
    exit 130, stderr says the bag was not written."""
    pytest.importorskip("rosbags")
    import lettuce_harvester.tools.bag_cmd as bag_cmd
    from lettuce_harvester.sim.ideal_camera import IdealCamera

    real = IdealCamera.observe
    calls = {"n": 0}

    def observe(self: IdealCamera, t: float, pose: Pose):  # noqa: ANN202
        calls["n"] += 1
        if calls["n"] == 200:
            raise KeyboardInterrupt
        return real(self, t, pose)

    def no_record(*a: object, **k: object) -> None:
        raise AssertionError("an interrupted run was recorded")

    monkeypatch.setattr(IdealCamera, "observe", observe)
    monkeypatch.setattr(bag_cmd, "record_run", no_record)
    bag = tmp_path / "bag"
    assert main(["simulate", "--scenario", "paper", "--bag", str(bag), "--json"]) == 130
    assert calls["n"] == 200  # at once: no frame observed (regenerated) after the Ctrl-C
    cap = capsys.readouterr()
    assert json.loads(cap.out)["reason"] == "interrupted"
    assert "bag not written" in cap.err and not bag.exists()


def test_interrupt_while_writing_leaves_no_truncated_bag(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C while the bag is written: the partial bag is removed, exit 130; and a bag cut
    short in a way that still closes the writer (removal disabled here) says complete: false
    (recording_incomplete), which replay reports as incomplete, never complete."""
    pytest.importorskip("rosbags")
    from lettuce_harvester.tools import bag_io, bag_record

    real = bag_io.BagWriter.write
    calls = {"n": 0}

    def write(self: bag_io.BagWriter, topic: str, t_ns: int, msg: object) -> None:
        calls["n"] += 1
        if calls["n"] == 300:
            raise KeyboardInterrupt
        real(self, topic, t_ns, msg)

    monkeypatch.setattr(bag_io.BagWriter, "write", write)
    field_file = _short_file(tmp_path)
    bag = tmp_path / "bag"
    assert main(["simulate", "--field", str(field_file), "--bag", str(bag)]) == 130
    assert "no bag written" in capsys.readouterr().err and not bag.exists()

    calls["n"] = 0
    monkeypatch.setattr(bag_record.shutil, "rmtree", lambda *a, **k: None)
    assert main(["simulate", "--field", str(field_file), "--bag", str(bag)]) == 130
    capsys.readouterr()
    monkeypatch.setattr(bag_io.BagWriter, "write", real)
    from lettuce_harvester.tools.bag_io import inspect_bag

    custom = inspect_bag(bag).custom
    assert custom["lettuce_harvester.complete"] == "false"
    assert "lettuce_harvester.params" not in custom
    assert _replay([str(bag), "--json"]) == 2  # no recorded params: no silent default
    err = capsys.readouterr().err
    assert "no custom_data lettuce_harvester.params" in err and "--params" in err
    assert _replay([str(bag), "--params", "config/mpc.yaml", "--mode", "open", "--json"]) == 1
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["complete"] is False
    assert out["reason"] == "recorded_incomplete:recording_incomplete"
    assert "replay did not complete" in cap.err


def test_replay_of_a_bag_of_ours_without_params_or_completion_word(
        short_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bag recorded by simulate that lost its params (and its 'complete' word) is never
    replayed with default params, nor reported complete."""
    bag = _with_custom(short_bag, tmp_path / "cut", params=None, complete=None)
    assert _replay([str(bag), "--json"]) == 2
    assert str(bag) in capsys.readouterr().err
    assert _replay([str(bag), "--params", "config/mpc.yaml", "--mode", "open", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["complete"] is False


def test_replay_refuses_commands_stored_out_of_log_time_order(
        short_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """track_command messages stored with log times out of order (neighbours swapped; the
    reader returns them sorted by log time, so the command sequence is scrambled and the old
    code reported commands differing with identical parameters): refused, counted, exit 2."""
    def swap(times: list[int]) -> list[int]:
        t = list(times)
        for i in range(10, len(t) - 1, 7):
            t[i], t[i + 1] = t[i + 1], t[i]
        return t

    bag = _rewrite(short_bag, tmp_path / "ooo", command_times=swap)
    assert _replay([str(bag), "--mode", "open", "--json"]) == 2
    err = capsys.readouterr().err
    assert "out of log-time order" in err and "/track_command" in err and str(bag) in err
    ok = _rewrite(short_bag, tmp_path / "inorder")  # the same rewrite, times untouched
    assert _replay([str(ok), "--mode", "open", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["open_loop"]["differ"] == 0


def test_replay_drops_absurd_and_foreign_frame_odometry(
        short_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Odometry at y = -1e300 or in frame 'map' is dropped and counted; a bag with no usable
    odometry is refused (exit 2), naming the reason and the frames."""
    def far(topic: str, msg: object) -> None:
        if topic == "odom":
            msg.pose.pose.position.x = -1e300  # REP-103 x forward = core y

    bag = _rewrite(short_bag, tmp_path / "far", edit=far)
    assert _replay([str(bag), "--json"]) == 2
    err = capsys.readouterr().err
    assert "no usable odometry" in err and "odom_absurd" in err

    def in_map(topic: str, msg: object) -> None:
        if topic == "odom":
            msg.header.frame_id = "map"

    bag = _rewrite(short_bag, tmp_path / "map", edit=in_map)
    assert _replay([str(bag), "--json"]) == 2
    err = capsys.readouterr().err
    assert "'map'" in err and "expected 'odom'" in err and "odom_wrong_frame" in err

    seen = {"n": 0}

    def one_far(topic: str, msg: object) -> None:
        if topic == "odom":
            seen["n"] += 1
            if seen["n"] == 50:
                msg.pose.pose.position.x = -1e300

    bag = _rewrite(short_bag, tmp_path / "one_far", edit=one_far)
    assert _replay([str(bag), "--mode", "open", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["read_counts"] == {"odom_absurd": 1}
    assert any("1 of" in n and "odom_absurd" in n for n in out["notes"])


@pytest.mark.parametrize("key, value, words", [
    ("params", "mpc_controller: [", ["lettuce_harvester.params", "not valid YAML"]),
    ("params", "- 1\n- 2\n", ["lettuce_harvester.params", "expected a mapping"]),
    ("sim", "sim: {seed: [", ["lettuce_harvester.sim", "not valid YAML"]),
    ("sim", "sim: 3\n", ["lettuce_harvester.sim", "invalid"]),
    ("field", "[1, 2]", ["lettuce_harvester.field", "expected a mapping"]),
    ("metrics", "[1, 2]", ["lettuce_harvester.metrics", "expected an object"]),
    ("metrics", "{", ["lettuce_harvester.metrics", "not valid JSON"]),
    ("time_origin_ns", "1" + "0" * 30, ["lettuce_harvester.time_origin_ns", "integer"]),
    ("time_origin_ns", "-5", ["lettuce_harvester.time_origin_ns", "integer"]),
])
def test_replay_of_bad_recorded_metadata_exits_2(
        key: str, value: str, words: list[str], short_bag: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Bad YAML/JSON or types in the recorder's metadata: one message naming the bag and the
    record, exit 2, no traceback."""
    bag = _with_custom(short_bag, tmp_path / "bad", **{key: value})
    assert _replay([str(bag), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    for w in [str(bag), *words]:
        assert w in cap.err
    assert "Traceback" not in cap.err


def test_replay_output_paths(short_bag: Path, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    """--save-field onto an existing file is refused unless --force; --out that is a file
    exits 2 before the replay."""
    f = tmp_path / "row.yaml"
    f.write_text("keep: me\n")
    assert _replay([str(short_bag), "--mode", "open", "--save-field", str(f)]) == 2
    assert str(f) in capsys.readouterr().err and f.read_text() == "keep: me\n"
    assert _replay([str(short_bag), "--mode", "open", "--save-field", str(f), "--force"]) == 0
    assert "lettuce" in f.read_text()
    capsys.readouterr()
    assert _replay([str(short_bag), "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


# ----------------------------------------------------------------- item 10: MpcCore inputs


def _mpc(**over: object):  # noqa: ANN202 - MpcCore
    from lettuce_harvester.nodes import mpc_core
    from lettuce_harvester.nodes.node_params import ParamTable

    return mpc_core.MpcCore(ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat,
                                       over).config)


def test_mpc_core_refuses_nonfinite_stamps_and_times_without_raising() -> None:
    """NaN / inf stamps and clocks are refused and counted per reason; step(inf) is STOP with
    status invalid_time; nothing raises and control resumes with good inputs."""
    from lettuce_harvester.control.commands import TrackCommand

    core = _mpc()
    nan, inf = float("nan"), float("inf")
    p = Pose(0.3, -1.35, 0.0)
    assert not core.on_odom(nan, p, 1.0, 1.0)
    assert not core.on_odom(1.0, p, nan, 1.0)
    assert not core.on_odom(1.0, p, 1.0, inf)
    assert not core.on_odom(1.0, Pose(0.3, nan, 0.0), 1.0, 1.0)
    assert not core.on_detections(inf, np.zeros((0, 2)), 1.0, 1.0)
    assert not core.on_detections(1.0, np.zeros((0, 2)), -inf, 1.0)
    for now, mono in ((inf, 1.0), (nan, 1.0), (1.0, nan)):
        s = core.step(now, mono)
        assert s.command is TrackCommand.STOP and s.status == "invalid_time"
    assert core.rejected == {"odom_nonfinite_stamp": 1, "odom_nonfinite_time": 2,
                             "odom_nonfinite_pose": 1, "detections_nonfinite_stamp": 1,
                             "detections_nonfinite_time": 1, "step_nonfinite_time": 3}
    core.on_clock_jump(nan, 1.0)  # counted, treated as a jump, no raise
    assert core.rejected["clock_jump_nonfinite_time"] == 1
    statuses = []
    for k in range(5):
        t = 2.0 + 0.04 * k
        assert core.on_odom(t, p, t, t)
        assert core.on_detections(t, np.array([[0.0, 1.1]]), t, t)
        statuses.append(core.step(t, t).status)
    assert statuses[-1] in ("tracking", "blind")
    core.step(1e308, 3.0)  # a huge finite time: a clock jump, no OverflowError
    assert core.diagnostics("mpc_controller").values["rejected_inputs"] == "10"


def test_mpc_core_refuses_a_frame_older_than_the_odometry_buffer() -> None:
    """Odometry at 100 Hz fills the 400-pose buffer (4 s); a frame stamped 1 s before its
    oldest pose was placed with the current pose (27 cm off at 0.06 m/s over 4.5 s): now it
    is refused and counted. A frame just before the buffer (within the odometry timeout) still
    gets the oldest pose."""
    core = _mpc()
    head = np.array([[0.0, 1.1]])
    for k in range(500):
        t = 0.01 * k
        assert core.on_odom(t, Pose(0.3, 0.06 * t, 0.0), t, t)
    oldest = core._odom[0][0]
    now = 0.01 * 499
    assert not core.on_detections(oldest - 1.0, head, now, now)
    assert core.rejected == {"detections_older_than_odometry": 1}
    assert core.on_detections(oldest - 0.1, head, now, now)
    assert core._frame is not None and core._frame.pose == core._odom[0][1]


def test_mpc_core_places_an_early_frame_when_odometry_arrives_or_refuses_it() -> None:
    """A frame received before any odometry is placed at the step with the odometry around
    its stamp; when all odometry is newer than it by more than the timeout, it is refused
    and counted instead of being placed with the current pose."""
    head = np.array([[0.0, 1.1]])
    for first_odom, used in ((0.1, True), (1.0, False)):
        core = _mpc()
        rx = first_odom - 0.01  # received (late) just before the first odometry
        assert core.on_detections(0.0, head, rx, rx)
        for k in range(3):
            t = first_odom + 0.04 * k
            core.on_odom(t, Pose(0.3, 0.06 * t, 0.0), t, t)
        core.step(first_odom + 0.08, first_odom + 0.08)
        assert (core.controller.stats.detections > 0) is used
        assert core.rejected == ({} if used else {"detections_older_than_odometry": 1})


def test_bag_folder_parents_are_created(tmp_path: Path) -> None:
    """``--bag out/run_bag`` in a fresh checkout (the README's Foxglove command): the missing
    parent folder is created, the bag path itself must still be new."""
    from lettuce_harvester.tools.outputs import check_new_dir

    target = tmp_path / "out" / "deeper" / "run_bag"
    assert check_new_dir(target, "--bag") == target and target.parent.is_dir()
    assert not target.exists()
