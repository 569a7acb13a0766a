"""The nodes' pure-Python cores wired together and driven by the in-process simulator (no
rclpy), every hop through the message conversions: sim -> odom / detections messages ->
MpcCore -> track_command -> BridgeCore -> CAN (virtual bus) -> ECU emulator -> plant.
Also: stale-input behaviour, live parameter changes, the bridge's life cycle, the camera core
on rendered frames, and the launch files against setup.py.
"""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("rosbags", reason="rosbags not installed: pip install -r requirements.txt")

import ast
import dataclasses
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes import bridge_core, camera_core, mpc_core, sim_core
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.nodes.launch_support import EXECUTABLES, node_parameters
from lettuce_harvester.nodes.node_params import ParamTable
from lettuce_harvester.params import ParamError, load_params_file
from lettuce_harvester.sim.field import Field
from lettuce_harvester.sim.scenarios import paper

ROOT = Path(__file__).resolve().parents[1]
typesys = pytest.importorskip("rosbags.typesys", reason="rosbags provides the Jazzy classes")
F = cv.RosbagsFactory(typesys.get_typestore(typesys.Stores.ROS2_JAZZY))


def tables(channel: str, actuators: str = "virtual", **sim: Any) -> dict[str, ParamTable]:
    sim_over = {"sim.actuators": actuators, "node.can_channel": channel, **sim}
    return {
        "sim": ParamTable(sim_core.sim_groups(), sim_core.sim_config_from_flat, sim_over),
        "mpc": ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat),
        "bridge": ParamTable(bridge_core.bridge_groups(), bridge_core.bridge_config_from_flat,
                             {"bus.interface": "virtual", "bus.channel": channel}),
    }


def drive(fld: Field, actuators: str = "virtual", max_steps: int = 4000,
          camera: camera_core.CameraCore | None = None, **sim: Any) -> tuple[sim_core.SimCore,
                                                                        mpc_core.MpcCore,
                                                                        bridge_core.BridgeCore]:
    """The whole node graph, one loop iteration per simulation step, through messages."""
    channel = f"wiring-{uuid.uuid4().hex}"
    t = tables(channel, actuators, **sim)
    sim = sim_core.SimCore(fld, t["sim"].config)
    mpc = mpc_core.MpcCore(t["mpc"].config)
    bridge = bridge_core.BridgeCore(t["bridge"].config)
    try:
        assert bridge.configure(0.0) and bridge.activate(0.0)
        while not sim.done and sim.steps < max_steps:
            obs = sim.observe()
            now = obs.t_ns * 1e-9
            stamp = cv.ns_to_stamp(F, obs.t_ns)
            odom = cv.pose_to_odometry(F, obs.pose, stamp, obs.speed_mps, obs.yaw_rate_radps)
            mpc.on_odom(*cv.odometry_to_pose(odom), now, now)
            if obs.image is not None:
                assert camera is not None
                img, enc = cv.image_to_array(cv.array_to_image(F, obs.image, "bgr8", stamp))
                frame = camera.process(img, enc, now)
                pts = frame.points
            else:
                pts = obs.detections
            msg = cv.detections_to_pose_array(F, pts, stamp)
            mpc.on_detections(*cv.pose_array_to_points(msg), now, now)
            cmd = cv.int8_to_command(cv.command_to_int8(F, mpc.step(now, now).command))
            sim.on_command(cmd)
            bridge.on_command(int(cmd), now)
            bridge.tick(now)
            sim.advance()
    finally:
        bridge.cleanup(sim.t_s)
        sim.close()
    return sim, mpc, bridge


def test_paper_row_through_all_cores_and_the_can_bus_within_10_mm() -> None:
    sim, mpc, bridge = drive(paper())
    m = sim.metrics()
    assert sim.done
    assert m["heads_reached"] == m["heads"] == 10
    assert m["max_abs_d_lc"] <= 0.010, m["d_lc"]
    ecu = sim.actuators.ecu
    assert ecu.accepted > 1000 and ecu.rejected_total == 0 and ecu.watchdog_trips == 0
    assert mpc.controller.stats.solves > 1000 and not mpc.rejected
    d = mpc.diagnostics("mpc_controller")
    assert d.values["status"] in ("tracking", "blind") and int(d.values["solves"]) > 1000
    assert bridge.state == "unconfigured"  # cleaned up


def test_direct_actuators_short_row_within_10_mm() -> None:
    heads = np.column_stack((0.30 + np.array([0.0, 0.015, -0.01, 0.02]),
                             0.6 + 0.3 * np.arange(4)))
    fld = Field(lettuce=heads, start=Pose(0.31, -0.6, 0.0), name="short")
    sim, _, _ = drive(fld, actuators="direct")
    m = sim.metrics()
    assert m["heads_reached"] == 4 and m["max_abs_d_lc"] <= 0.010, m["d_lc"]


# --------------------------------------------------------------------------- MPC core rules


def make_mpc(**over: Any) -> mpc_core.MpcCore:
    return mpc_core.MpcCore(ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat,
                                    over).config)


def test_stop_until_inputs_arrive_and_on_stale_inputs() -> None:
    core = make_mpc()
    assert core.step(0.0, 0.0).status == "waiting"
    head = np.array([[0.05, 1.1]])  # off to the right: the controller turns
    core.on_odom(0.0, Pose(0.0, 0.0, 0.0), 0.0, 0.0)
    core.on_detections(0.0, head, 0.0, 0.0)
    first = core.step(0.0, 0.0)  # both fresh: it drives (head not yet confirmed)
    assert first.status == "blind" and first.command is TrackCommand.STRAIGHT
    # drive a few periods with fresh inputs: the command is a driving one
    cmds = []
    for k in range(1, 20):
        t = 0.04 * k
        core.on_odom(t, Pose(0.0, 0.0024 * k, 0.0), t, t)
        core.on_detections(t, head - [0.0, 0.0024 * k], t, t)
        cmds.append(core.step(t, t).command)
    assert TrackCommand.STOP not in cmds[5:]
    # odometry stops: STOP after node.odom_timeout_s, every period, no held turn
    t_last = 0.04 * 19
    statuses = []
    for k in range(1, 15):
        t = t_last + 0.04 * k
        core.on_detections(t, head, t, t)
        s = core.step(t, t)
        statuses.append((s.status, s.command))
    assert ("stale_odom", TrackCommand.STOP) in statuses
    after = statuses[[s for s, _ in statuses].index("stale_odom"):]
    assert all(c is TrackCommand.STOP for _, c in after)
    # detections stop (odometry fresh): STOP after node.detections_timeout_s
    core2 = make_mpc(**{"node.detections_timeout_s": 0.2})
    core2.on_detections(0.0, head, 0.0, 0.0)
    out = []
    for k in range(12):
        t = 0.04 * k
        core2.on_odom(t, Pose(0.0, 0.0, 0.0), t, t)
        out.append(core2.step(t, t))
    assert out[-1].status == "stale_detections" and out[-1].command is TrackCommand.STOP
    assert core2.counters["stale_detections_periods"] >= 5


def test_future_and_out_of_order_inputs_are_refused_and_counted() -> None:
    core = make_mpc()
    assert not core.on_odom(5.0, Pose(0, 0, 0), now_s=1.0, mono_s=1.0)
    assert core.on_odom(1.0, Pose(0, 0, 0), 1.0, 1.0)
    assert not core.on_odom(0.5, Pose(0, 0, 0), 1.0, 1.0)
    assert core.on_detections(1.0, np.zeros((0, 2)), 1.0, 1.0)
    assert not core.on_detections(0.9, np.zeros((0, 2)), 1.0, 1.0)
    assert core.rejected == {"odom_future_stamp": 1, "odom_out_of_order": 1,
                             "detections_out_of_order": 1}
    d = core.diagnostics("mpc_controller")
    assert d.values["rejected_inputs"] == "3" and d.level >= 1


def test_pose_at_detection_stamp_is_interpolated() -> None:
    core = make_mpc()
    core.on_odom(0.0, Pose(0.0, 0.0, 0.0), 0.0, 0.0)
    core.on_odom(0.1, Pose(0.01, 0.02, 0.1), 0.1, 0.1)
    p = core.pose_at(0.05)
    assert p is not None and np.allclose(p, (0.005, 0.01, 0.05))
    assert core.pose_at(10.0) is None  # far outside: "current pose" is used instead


def test_a_frame_received_before_the_odometry_of_its_stamp_gets_that_pose() -> None:
    """Through DDS a frame's detections may run before the odometry of the same stamp: the
    frame is placed with the pose at its stamp (here 4 cm further on), not the older one."""
    core = make_mpc()
    seen: list[object] = []
    step = core.controller.step

    def recording(t: float, pose: Pose, frame: object) -> object:
        seen.append(frame)
        return step(t, pose, frame)

    core.controller.step = recording  # type: ignore[method-assign]
    core.on_odom(1.00, Pose(0.0, 1.00, 0.0), 1.00, 1.00)
    assert core.on_detections(1.04, np.array([[0.0, 1.0]]), 1.04, 1.04)
    core.on_odom(1.04, Pose(0.0, 1.04, 0.0), 1.04, 1.04)
    core.step(1.04, 1.04)
    assert seen and seen[0].pose == Pose(0.0, 1.04, 0.0)


def test_odometry_is_extrapolated_with_the_commands_sent() -> None:
    core = make_mpc()
    core._sent.append((0.0, TrackCommand.STRAIGHT))
    core.on_odom(1.0, Pose(0.0, 1.0, 0.0), 1.0, 1.0)
    p = core._current_pose(1.1)
    assert np.isclose(p.y, 1.0 + 0.06 * 0.1) and np.isclose(p.x, 0.0)
    off = make_mpc(**{"node.extrapolate_odom": False})
    off.on_odom(1.0, Pose(0.0, 1.0, 0.0), 1.0, 1.0)
    assert off._current_pose(1.1) == Pose(0.0, 1.0, 0.0)


def test_live_parameter_change_is_refused_with_range_or_applied_between_steps() -> None:
    table = ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat)
    ok, reason, _ = table.check({"mpc.horizon_steps": 0})
    assert not ok and "mpc.horizon_steps" in reason and "[1, 30]" in reason
    ok, reason, _ = table.check({"mpc.solver": "magic"})
    assert not ok and "'sphere'" in reason
    ok, reason, _ = table.check({"mpc.q": [1.0]})
    assert not ok and "2 float" in reason
    ok, reason, _ = table.check({"window.offset_m": -1.0, "window.length_m": 0.5})
    assert not ok and "window" in reason  # the component's cross-field check
    assert table.check({"use_sim_time": True})[0]  # not ours: passes
    core = mpc_core.MpcCore(table.config)
    for k in range(3):
        core.on_odom(0.04 * k, Pose(0.3, -1.35, 0.0), 0.04 * k, 0.04 * k)
        core.on_detections(0.04 * k, np.array([[0.0, 1.1]]), 0.04 * k, 0.04 * k)
        assert core.step(0.04 * k, 0.04 * k).reference.shape == (14, 2)
    ok, _, _ = table.check({"mpc.horizon_steps": 8, "mpc.switch_penalty": 0.5})
    assert ok
    core.set_config(table.commit({"mpc.horizon_steps": 8, "mpc.switch_penalty": 0.5}))
    core.on_odom(0.12, Pose(0.3, -1.35, 0.0), 0.12, 0.12)
    core.on_detections(0.12, np.array([[0.0, 1.1]]), 0.12, 0.12)
    step = core.step(0.12, 0.12)
    assert step.reference.shape == (9, 2) and core.counters["missed_periods"] == 0
    assert len(core.controller.tracker.tracks) >= 1  # the head map survived the change


# --------------------------------------------------------------------------- bridge core


def test_bridge_lifecycle_puts_stop_on_the_bus() -> None:
    import can

    from lettuce_harvester.can.protocol import HarvesterProtocol

    channel = f"bridge-{uuid.uuid4().hex}"
    cfg = ParamTable(bridge_core.bridge_groups(), bridge_core.bridge_config_from_flat,
                     {"bus.interface": "virtual", "bus.channel": channel,
                      "bridge.require_status": False}).config  # no ECU on this bus
    listener = can.Bus(interface="virtual", channel=channel)
    proto = HarvesterProtocol()

    def frames() -> list[Any]:
        out = []
        while (m := listener.recv(0.0)) is not None:
            out.append(proto.decode(m))
        return out

    core = bridge_core.BridgeCore(cfg)
    try:
        assert not core.on_command(2, 0.0) and core.counters["ignored_inactive"] == 1
        assert core.configure(0.0)
        first = frames()
        assert first and all(f.command is TrackCommand.STOP for f in first)
        assert core.activate(0.0)
        assert core.on_command(int(TrackCommand.LEFT), 0.01)
        assert frames()[-1].command is TrackCommand.LEFT
        assert not core.on_command(9, 0.02)  # refused by the bridge, counted there
        core.deactivate(0.05)
        assert frames()[-1].command is TrackCommand.STOP
        assert not core.on_command(int(TrackCommand.LEFT), 0.06)
        core.tick(0.5)  # inactive: no frames
        assert frames() == []
        core.on_e_stop(True, 0.6)
        core.cleanup(0.7)
        last = frames()
        assert last and last[-1].command is TrackCommand.STOP
        assert core.state == "unconfigured" and core.bridge is None
        assert core.diagnostics("can_bridge").values["lifecycle_state"] == "unconfigured"
    finally:
        listener.shutdown()


def test_bridge_configure_fails_when_the_bus_cannot_open() -> None:
    def broken(params: Any) -> Any:
        raise OSError("no such device can9")

    cfg = ParamTable(bridge_core.bridge_groups(), bridge_core.bridge_config_from_flat,
                     {"bus.channel": "can9"}).config
    core = bridge_core.BridgeCore(cfg, bus_factory=broken)
    assert not core.configure(0.0)
    assert "can9" in core.last_error and core.state == "unconfigured"
    d = core.diagnostics("can_bridge")
    assert d.level == 2 and "can9" in d.message


def test_bridge_configure_turns_an_exception_into_a_failure(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import lettuce_harvester.can.bridge as bridge_module

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise ImportError("No module named 'cantools'")

    monkeypatch.setattr(bridge_module, "CanBridge", broken)
    cfg = ParamTable(bridge_core.bridge_groups(), bridge_core.bridge_config_from_flat,
                     {"bus.interface": "virtual",
                      "bus.channel": f"bridge-{uuid.uuid4().hex}"}).config
    core = bridge_core.BridgeCore(cfg)
    assert not core.configure(0.0)  # no exception escapes (rclpy would swallow it)
    assert core.last_error.startswith("configure failed: ImportError(")
    assert "cantools" in core.last_error
    assert core.state == "unconfigured" and core.bridge is None
    assert "cantools" in core.diagnostics("can_bridge").message
    monkeypatch.undo()
    try:
        assert core.configure(0.0) and core.last_error == ""
    finally:
        core.cleanup(0.1)


# --------------------------------------------------------------------------- camera core


def test_camera_core_on_rendered_frames_through_image_messages() -> None:
    pytest.importorskip("cv2")
    from lettuce_harvester.perception.camera_model import CameraModel
    from lettuce_harvester.sim.camera_render import SceneRenderer

    fld = paper()
    table = ParamTable(camera_core.camera_groups(), camera_core.camera_config_from_flat)
    camera = camera_core.CameraCore(table.config)
    renderer = SceneRenderer(fld, CameraModel(), seed=3)
    found = 0
    for k, y in enumerate(np.linspace(-0.9, 1.5, 4)):
        pose = Pose(0.31, float(y), 0.01)
        frame = renderer.render(pose, frame=k)
        for enc, img in (("bgr8", frame.image), ("rgb8", frame.image[:, :, ::-1].copy())):
            arr, e = cv.image_to_array(cv.array_to_image(F, img, enc, 0.04 * k))
            out = camera.process(arr, e, 0.04 * k)
            assert out.error is None
            truth = frame.truth.heads_vehicle[frame.truth.in_window]
            for p in truth:
                assert len(out.points) and np.min(np.hypot(*(out.points - p).T)) < 0.010
                found += 1
    assert found >= 4
    assert camera.counters["frames"] == 8
    mono = camera.process(frame.image[:, :, 1].copy(), "mono8", 1.0)
    assert mono.points.shape == (0, 2) and camera.counters["mono_frames"] == 1
    small = camera.process(np.ascontiguousarray(frame.image[::2, ::2]), "bgr8", 1.1)
    assert small.error is None and camera.counters["resized_models"] == 1
    camera.reject("encoding")
    d = camera.diagnostics("camera_node")
    assert d.values["refused.encoding"] == "1" and d.level == 1


# --------------------------------------------------------------------------- configuration


def _console_scripts() -> dict[str, str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values, strict=True):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    entries = [ast.literal_eval(e) for e in v.elts]
                    return {e.split("=")[0].strip(): e.split("=")[1].strip() for e in entries}
    raise AssertionError("no console_scripts in setup.py")


@pytest.mark.parametrize("launch", ["sim.launch.py", "harvester.launch.py"])
def test_launch_files_parse_and_name_installed_executables(launch: str) -> None:
    source = (ROOT / "launch" / launch).read_text()
    tree = ast.parse(source)
    compile(source, launch, "exec")
    scripts = _console_scripts()
    funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    consts = {t.id: ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    named = set()
    calls = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Node":
            kw = {k.arg: k.value for k in node.keywords}
            pkg = kw["package"]
            value = consts[pkg.id] if isinstance(pkg, ast.Name) else ast.literal_eval(pkg)
            if value == "rviz2":  # optional viewer: only behind a launch condition
                assert launch == "sim.launch.py" and "condition" in kw
                continue
            assert value == "lettuce_harvester"
            assert {"executable", "name", "namespace", "parameters"} <= set(kw)
            calls += 1
    assert calls >= 1
    # the executables come from the node names the launch file iterates over
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and node.value in EXECUTABLES:
            named.add(node.value)
    expected = {"camera_node", "mpc_controller", "can_bridge"}
    if launch == "sim.launch.py":
        expected.add("sim_vehicle")
    assert named == expected
    for name in named:
        module, func = scripts[EXECUTABLES[name]].split(":")
        assert func == "main" and (ROOT / (module.replace(".", "/") + ".py")).is_file()


def test_view_configs_are_installed_and_name_the_package_topics() -> None:
    """rviz/sim.rviz and config/foxglove/layout.json: installed by setup.py, and every topic
    they show is one the nodes publish (relative in RViz, so namespace:= still works)."""
    import json

    setup = (ROOT / "setup.py").read_text()
    assert '"rviz/*.rviz"' in setup and '"config/foxglove/*.json"' in setup
    topics = {"mpc/reference_path", "mpc/predicted_path", "mpc/heads", "sim/lettuce_truth",
              "lettuce/detections", "lettuce/debug_image"}
    rviz = (ROOT / "rviz" / "sim.rviz").read_text()
    assert "rviz_default_plugins/TF" in rviz and "Fixed Frame: odom" in rviz
    for t in topics:
        assert f"Value: {t}\n" in rviz, t
    layout = json.loads((ROOT / "config" / "foxglove" / "layout.json").read_text())
    text = json.dumps(layout)
    for t in topics | {"tf"}:
        assert f'"/{t}"' in text, t


@pytest.mark.parametrize("node,component", [("camera_node", "camera.yaml"),
                                            ("mpc_controller", "mpc.yaml"),
                                            ("can_bridge", "can_bridge.yaml"),
                                            ("sim_vehicle", "sim_vehicle.yaml")])
def test_shipped_params_files_validate_for_each_node(node: str, component: str) -> None:
    files = [ROOT / "config" / component, ROOT / "config" / "nodes.yaml"]
    params = node_parameters(node, files, use_sim_time=True)
    assert params["use_sim_time"] is True
    groups = {"camera_node": camera_core.camera_groups, "mpc_controller": mpc_core.mpc_groups,
              "can_bridge": bridge_core.bridge_groups, "sim_vehicle": sim_core.sim_groups}[node]()
    table = ParamTable(groups, {"camera_node": camera_core.camera_config_from_flat,
                                "mpc_controller": mpc_core.mpc_config_from_flat,
                                "can_bridge": bridge_core.bridge_config_from_flat,
                                "sim_vehicle": sim_core.sim_config_from_flat}[node])
    ok, reason, _ = table.check({k: v for k, v in params.items() if k != "use_sim_time"})
    assert ok, reason
    # config/nodes.yaml holds exactly the node.* defaults
    nodes = load_params_file(ROOT / "config" / "nodes.yaml", node)
    assert nodes == {k: s.default for k, s in table.specs.items() if k.startswith("node.")}


def test_launch_parameters_coerce_and_refuse() -> None:
    files = [ROOT / "config" / "mpc.yaml"]
    p = node_parameters("mpc_controller", files, {"mpc.horizon_s": 12})
    assert p["mpc.horizon_s"] == 12.0 and isinstance(p["mpc.horizon_s"], float)
    with pytest.raises(ParamError, match=r"\[1, 30\]"):
        node_parameters("mpc_controller", files, {"mpc.horizon_steps": 99})
    with pytest.raises(ParamError, match="unknown parameter"):
        node_parameters("mpc_controller", files, {"mpc.nope": 1})


def test_pure_modules_do_not_import_rclpy() -> None:
    """The cores and conversions import (and run) without ROS; rclpy stays in the nodes."""
    code = ("import sys\n"
            "import lettuce_harvester.nodes.conversions, lettuce_harvester.nodes.camera_core\n"
            "import lettuce_harvester.nodes.mpc_core, lettuce_harvester.nodes.bridge_core\n"
            "import lettuce_harvester.nodes.sim_core\n"
            "import lettuce_harvester.nodes.diagnostics, lettuce_harvester.nodes.node_params\n"
            "import lettuce_harvester.nodes.launch_support\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces',"
            " 'launch', 'launch_ros')]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)


def test_sim_core_refuses_a_missing_field_file(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match="not a file"):
        sim_core.sim_config_from_flat({"sim.field_file": str(tmp_path / "none.yaml")})
    cfg = sim_core.sim_config_from_flat({})
    assert dataclasses.replace(cfg.sim, field_file="").scenario == "paper"


def test_sim_core_catches_up_and_records_the_states_passed_over() -> None:
    cfg = sim_core.sim_config_from_flat({})
    core = sim_core.SimCore(paper(), cfg)
    try:
        core.observe()
        assert core.advance_to(1, 50) == 1 and core.caught_up_steps == 0
        core.observe()
        assert core.advance_to(30, 50) == 29 and core.steps == 30
        assert core.caught_up_steps == 28
        assert len(core.tips) == 30  # steps 0..29 observed; the caller observes step 30
        core.observe()
        assert core.advance_to(200, 50) == 50 and core.steps == 80  # capped
        assert core.advance_to(80, 50) == 0  # nothing due
        assert core.t_ns == 80 * core.step_ns
        assert core.diagnostics("sim_vehicle").values["caught_up_steps"] == str(28 + 49)
    finally:
        core.close()


def test_read_only_parameters_exist() -> None:
    from lettuce_harvester.nodes import node_params as npm

    for names, groups in ((npm.CAMERA_READ_ONLY, camera_core.camera_groups()),
                          (npm.MPC_READ_ONLY, mpc_core.mpc_groups()),
                          (npm.BRIDGE_READ_ONLY, bridge_core.bridge_groups())):
        table = ParamTable(groups, lambda flat: flat)
        assert names and set(names) <= set(table.specs), names


@pytest.mark.parametrize("image", [np.zeros((0, 0, 3), np.uint8), np.zeros(()), None])
def test_camera_core_refuses_arrays_no_conversion_produces(image: Any) -> None:
    """Empty, 0-d or missing images are refused and counted, never raised."""
    pytest.importorskip("cv2")
    core = camera_core.CameraCore(camera_core.camera_config_from_flat({}))
    frame = core.process(image, "bgr8", 1.0)
    assert frame.error == "bad_image" and len(frame.points) == 0
    assert core.rejected == {"bad_image": 1}


def test_launch_passes_ros_standard_parameters_through(tmp_path: Path) -> None:
    """A params file with a ``/**`` section of ROS-standard parameters works with launch too
    (rcl applies them); unknown keys of our groups are still refused."""
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    start_type_description_service: false\n"
                 "    qos_overrides./odom.subscription.depth: 5\n")
    p = node_parameters("mpc_controller", [f])
    assert p["start_type_description_service"] is False
    assert p["qos_overrides./odom.subscription.depth"] == 5
    with pytest.raises(ParamError, match="unknown parameter"):
        node_parameters("mpc_controller", [f], {"mpc.nope": 1})


def test_camera_core_refuses_a_crop_with_the_cli_reason() -> None:
    """A 640x360 crop of the 640x480 calibration: refused with the same reason as the
    ``detect`` command and counted (scaling its intrinsics moved heads 64 mm); a binned
    320x240 frame (same aspect) is used with scaled intrinsics."""
    pytest.importorskip("cv2")
    from lettuce_harvester.perception.camera_model import camera_for

    core = camera_core.CameraCore(camera_core.camera_config_from_flat({}))
    crop = np.zeros((360, 640, 3), np.uint8)
    out = core.process(crop, "bgr8", 1.0)
    assert out.error == camera_for(core.config.camera, 640, 360)[1]
    assert "crop" in out.error and len(out.points) == 0
    assert core.rejected == {"size_mismatch": 1}
    assert core.diagnostics("camera_node").values["refused.size_mismatch"] == "1"
    binned = core.process(np.zeros((240, 320, 3), np.uint8), "bgr8", 1.1)
    assert binned.error != out.error and core.counters["resized_models"] == 1
