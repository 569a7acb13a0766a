"""Issue 12, the loaders: bad params, field and calibration files (and ``--set`` / ``--grid``
values) end in one bounded error naming the file or the key, never a traceback or a hang."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from loader_fuzz_inputs import OPENCV_CALIBRATION

from lettuce_harvester.can.config import EcuParams, load_bridge_config
from lettuce_harvester.control.config import ControllerConfig, load_controller_config
from lettuce_harvester.control.mpc import MpcParams
from lettuce_harvester.params import (
    MAX_ACTUATOR_LATENCY_S,
    MAX_YAML_DEPTH,
    ParamError,
    _PyLoader,
    load_params_file,
    parse_overrides,
    parse_yaml,
    specs,
)
from lettuce_harvester.perception.camera_model import (
    intrinsics_from_camera_info,
    load_calibration,
    load_camera_model,
)
from lettuce_harvester.sim.config import SimConfig, SimParams, load_sim_config
from lettuce_harvester.sim.field import FieldError, field_from_dict, load_field

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
BIG = "1" + "0" * 400  # an integer near 10**400: too large for a float
MPC_HEAD = "mpc_controller:\n  ros__parameters:\n"


def _write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def _bomb(levels: int = 9) -> list[str]:
    """Anchors a0..a8, each nine aliases of the one before: 9**9 strings when expanded."""
    lines = ['  - &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"  - &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return lines


# ------------------------------------------------------------------------ 1. alias bombs


def _load_in_child(call: str, path: Path) -> dict:
    """Run ``call`` on ``path`` in a fresh interpreter (a hang in C code, such as the repr of a
    10**9-node list, cannot be interrupted in-process) and return what it reports."""
    code = f"""
import json, sys, time
from lettuce_harvester.params import ParamError
from lettuce_harvester.sim.field import FieldError, load_field
from lettuce_harvester.params import load_params_file
t0 = time.perf_counter()
try:
    ({call})(sys.argv[1])
    out = {{"error": None}}
except (ParamError, FieldError) as exc:
    out = {{"error": str(exc)}}
out["seconds"] = time.perf_counter() - t0
print(json.dumps(out))
"""
    call_args = [sys.executable, "-c", code, str(path)]
    done = subprocess.run(call_args, capture_output=True, text=True, timeout=60,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def test_alias_bomb_in_a_params_file_is_refused_at_once(tmp_path: Path) -> None:
    """Before: the error message built a repr of 9**9 strings (hang, 1.3 GB)."""
    text = MPC_HEAD + "    mpc:\n      horizon_steps:\n" + "\n".join(
        "      " + line.strip() for line in _bomb()) + "\n"
    path = _write(tmp_path, "bomb.yaml", text)
    out = _load_in_child('lambda p: load_params_file(p, "mpc_controller")', path)
    assert out["seconds"] < 1.0
    assert out["error"].startswith(f"{path}: ") and "alias" in out["error"]
    assert len(out["error"]) < 1000


def test_alias_bomb_in_a_field_name_is_refused_at_once(tmp_path: Path) -> None:
    """Before: ``str()`` of the field's name walked 9**9 strings."""
    text = "lettuce: [[0, 1]]\nname:\n" + "\n".join(_bomb()) + "\n"
    path = _write(tmp_path, "bomb.yaml", text)
    out = _load_in_child("load_field", path)
    assert out["seconds"] < 1.0
    assert out["error"].startswith(f"{path}: ") and "alias" in out["error"]


@pytest.mark.parametrize("loader", [None, _PyLoader], ids=["libyaml", "python"])
def test_recursive_alias_is_refused(loader: type | None) -> None:
    with pytest.raises(ParamError, match="recursive"):
        parse_yaml("a: &a {b: *a}", "x.yaml", loader=loader)
    with pytest.raises(ParamError, match="recursive"):
        parse_yaml("a: &a [1, *a]", "x.yaml", loader=loader)


def test_a_few_aliases_still_load(tmp_path: Path) -> None:
    """Anchors sharing a block between sections (ROS params files do this) are fine."""
    path = _write(tmp_path, "p.yaml", "base: &b {horizon_steps: 9}\n" + MPC_HEAD
                  + "    mpc: *b\n")
    assert load_params_file(path, "mpc_controller") == {"mpc.horizon_steps": 9}


def test_error_messages_are_bounded(tmp_path: Path) -> None:
    """A huge value appears truncated in the message, never whole."""
    path = _write(tmp_path, "p.yaml", MPC_HEAD + "    mpc:\n      switch_penalty: ["
                  + ", ".join(["12345"] * 100_000) + "]\n")
    with pytest.raises(ParamError) as exc:
        load_controller_config(path)
    assert "mpc.switch_penalty" in str(exc.value) and len(str(exc.value)) < 600
    with pytest.raises(ParamError) as exc:
        parse_overrides(["mpc.q=" + "x" * 1_000_000], groups={"mpc": MpcParams})
    assert "mpc.q" in str(exc.value) and len(str(exc.value)) < 600
    with pytest.raises(FieldError) as exc:
        field_from_dict({"lettuce": [[0, 1]], "name": "n" * 1_000_000}, "row.yaml")
    assert "'name'" in str(exc.value) and len(str(exc.value)) < 300


def test_unknown_keys_of_mixed_types_are_reported(tmp_path: Path) -> None:
    """Before: sorting the unknown keys 1 and 'a' raised TypeError."""
    path = _write(tmp_path, "f.yaml", "lettuce: [[0, 1]]\n1: x\na: y\n")
    with pytest.raises(FieldError, match="unknown key"):
        load_field(path)
    with pytest.raises(FieldError, match="unknown condition"):
        field_from_dict({"lettuce": [[0, 1]], "conditions": {1: 2, "b": 3}}, "f.yaml")


# ------------------------------------------------------------- 2. numbers beyond a float


@pytest.mark.parametrize("doc, key", [
    ({"lettuce": [[0, int(BIG)]]}, "'lettuce[0][1]'"),
    ({"lettuce": [[0, 1]], "weeds": [[int(BIG), 0]]}, "'weeds[0][0]'"),
    ({"lettuce": [[0, 1]], "start": [0, int(BIG), 0]}, "'start[1]'"),
    ({"lettuce": [[0, 1]], "conditions": {"slip": [1, int(BIG)]}}, "'conditions.slip[1]'"),
    ({"lettuce": [[0, 1]], "conditions": {"actuator_latency": int(BIG)}},
     "'conditions.actuator_latency'"),
    ({"lettuce": [[0, 1]], "conditions": {"slip_period": -int(BIG)}},
     "'conditions.slip_period'"),
])
def test_field_numbers_too_large_for_a_float(doc: dict, key: str) -> None:
    with pytest.raises(FieldError) as exc:
        field_from_dict(doc, "row.yaml")
    msg = str(exc.value)
    assert msg.startswith("row.yaml: ") and key in msg and "too large for a float" in msg
    assert "(401 digits)" in msg and len(msg) < 300


def test_field_file_with_a_huge_integer(tmp_path: Path) -> None:
    path = _write(tmp_path, "f.yaml",
                  f"lettuce: [[0, 1]]\nconditions:\n  actuator_latency: {BIG}\n")
    with pytest.raises(FieldError,
                       match=r"conditions\.actuator_latency.*too large.*\[0\.0, 2\.0\]"):
        load_field(path)
    path = _write(tmp_path, "g.yaml", "lettuce: [[0, 1" + "0" * 5000 + "]]\n")
    with pytest.raises(FieldError, match=r"g\.yaml: .*5001 digits"):
        load_field(path)


def test_params_file_and_set_numbers_too_large_for_a_float(tmp_path: Path) -> None:
    path = _write(tmp_path, "p.yaml", MPC_HEAD + f"    mpc:\n      switch_penalty: {BIG}\n")
    with pytest.raises(ParamError) as exc:
        load_controller_config(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: mpc.switch_penalty = ") and "too large for a float" in msg
    assert "[0.0, 1000000.0]" in msg and len(msg) < 400
    for item in (f"mpc.switch_penalty={BIG}", f"mpc.q=[{BIG}, 1]", "mpc.switch_penalty=1e400"):
        with pytest.raises(ParamError, match=r"^--set: mpc\.(switch_penalty|q) .*too large"):
            load_controller_config(CONFIG / "mpc.yaml", overrides=[item])
    with pytest.raises(ParamError, match=r"--set: sim\.seed = .*out of range"):
        load_sim_config(None, [f"sim.seed={BIG}"])


def test_tune_grid_numbers_too_large_for_a_float() -> None:
    from lettuce_harvester.tools.tune import parse_grid

    with pytest.raises(ParamError, match=r"--grid mpc\.switch_penalty: .*too large"):
        parse_grid([f"mpc.switch_penalty=1,{BIG}"], ControllerConfig())


@pytest.mark.parametrize("info, words", [
    ({"width": 640, "height": 480, "k": [int(BIG), 0, 320, 0, 700, 240, 0, 0, 1]},
     ["K[0]", "too large for a float", "3x3"]),
    ({"width": float("inf"), "height": 480, "k": [700, 0, 320, 0, 700, 240, 0, 0, 1]},
     ["width = inf", "integer"]),
    ({"width": int(BIG), "height": 480, "k": [700, 0, 320, 0, 700, 240, 0, 0, 1]},
     ["width_px", "out of range", "[1, 100000]"]),
    ({"width": 640.7, "height": 480, "k": [700, 0, 320, 0, 700, 240, 0, 0, 1]},
     ["width = 640.7", "integer"]),
    ({"width": True, "height": 480, "k": [700, 0, 320, 0, 700, 240, 0, 0, 1]}, ["width"]),
    ({"width": 640, "height": 480, "k": [700, 0, 320, 0, 700, 240, 0, 0, 1],
      "distortion_coefficients": {"rows": 1, "cols": 5}}, ["without 'data'"]),
    ({"width": 640, "height": 480, "k": [[700, 0, 320], [0, 700, 240], [0, 0, 1]]},
     ["K[0]", "not a number"]),
])
def test_camera_info_bad_numbers(info: dict, words: list[str]) -> None:
    """Before: OverflowError (huge K, width .inf), silent truncation of 640.7, a D mapping
    without data silently read as no distortion."""
    with pytest.raises(ParamError) as exc:
        intrinsics_from_camera_info(info, "cam.yaml")
    assert str(exc.value).startswith("cam.yaml: ")
    for w in words:
        assert w in str(exc.value)


def test_camera_info_file_width_inf(tmp_path: Path) -> None:
    path = _write(tmp_path, "cam.yaml", "width: .inf\nheight: 480\n"
                  "k: [700, 0, 320, 0, 700, 240, 0, 0, 1]\n")
    with pytest.raises(ParamError, match=r"cam\.yaml: width = inf is not an integer"):
        load_calibration(path)


def test_cli_reports_a_huge_number_in_one_line(tmp_path: Path,
                                               capsys: pytest.CaptureFixture) -> None:
    from lettuce_harvester.tools.cli import main

    path = _write(tmp_path, "f.yaml", f"lettuce: [[0, {BIG}]]\n")
    assert main(["simulate", "--field", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and str(path) in err
    assert main(["simulate", "--set", f"mpc.switch_penalty={BIG}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--set: mpc.switch_penalty" in err


# ------------------------------------------------------------------- 3. deeply nested YAML

DEEP = {"flow": "[" * 5000 + "]" * 5000, "map": "{a: " * 3000 + "1" + "}" * 3000,
        "block": "\n" + "".join(" " * (2 * i) + f"k{i}:\n" for i in range(200)) + " " * 400
        + "1"}


@pytest.mark.parametrize("kind", sorted(DEEP))
def test_deep_nesting_in_a_field_file(tmp_path: Path, kind: str) -> None:
    path = _write(tmp_path, "f.yaml", "lettuce: " + DEEP[kind] + "\n")
    with pytest.raises(FieldError, match=r"f\.yaml: not valid YAML.*(nesting|depth)"):
        load_field(path)


@pytest.mark.parametrize("kind", sorted(DEEP))
def test_deep_nesting_in_params_files(tmp_path: Path, kind: str) -> None:
    """Params files (simulate --params, replay --params), can send --config, a calibration."""
    body = "    mpc: " + DEEP[kind].replace("\n", "\n      ") + "\n"
    path = _write(tmp_path, "p.yaml", MPC_HEAD + body)
    with pytest.raises(ParamError, match=r"p\.yaml: not valid YAML.*(nesting|depth)"):
        load_controller_config(path)  # simulate --params, replay --params
    can = _write(tmp_path, "can.yaml", "can_bridge:\n  ros__parameters:\n" + body)
    with pytest.raises(ParamError, match=r"can\.yaml: not valid YAML"):
        load_bridge_config(can)  # can send --config
    cal = _write(tmp_path, "cal.yaml", "width: 640\nheight: 480\nk: " + DEEP["flow"] + "\n")
    with pytest.raises(ParamError, match=r"cal\.yaml: not valid YAML"):
        load_calibration(cal)


def test_deep_nesting_in_tune_field_and_set(tmp_path: Path) -> None:
    from lettuce_harvester.tools.tune import rows_from_sources

    path = _write(tmp_path, "f.yaml", "lettuce: " + DEEP["flow"] + "\n")
    with pytest.raises(FieldError, match=r"f\.yaml: not valid YAML"):
        rows_from_sources(ControllerConfig(), fields=[path])  # tune --field
    with pytest.raises(ParamError, match=r"--set: value of 'mpc.q': not valid YAML.*nesting"):
        parse_overrides(["mpc.q=" + DEEP["flow"]])


@pytest.mark.parametrize("value", ["[" * 3000, "!!float ''", "2024-13-01"])
def test_tune_grid_values_that_yaml_cannot_read(value: str) -> None:
    """Before: RecursionError, IndexError, ValueError from yaml.safe_load in parse_grid."""
    from lettuce_harvester.tools.tune import parse_grid

    with pytest.raises(ParamError, match=r"^--grid: value of 'mpc.q': not valid YAML"):
        parse_grid([f"mpc.q={value}"], ControllerConfig())


@pytest.mark.parametrize("loader", [None, _PyLoader], ids=["libyaml", "python"])
def test_nesting_limit_of_both_parsers(loader: type | None) -> None:
    ok = "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1)
    assert parse_yaml(ok, "x", loader=loader) is not None
    with pytest.raises(ParamError, match="nesting deeper than"):
        parse_yaml("[" * 200 + "]" * 200, "x", loader=loader)
    with pytest.raises(ParamError, match="nesting deeper than"):
        parse_yaml("{a: " * 200 + "1" + "}" * 200, "x", loader=loader)


# --------------------------------------------------------------- 4. OpenCV calibration files

CV_GOOD = OPENCV_CALIBRATION  # a good OpenCV file, the fuzz tests' seed too
K_DATA = "data: [ 612.5, 0., 318.2, 0., 611.0, 242.7, 0., 0., 1. ]"
CV_BAD = {
    "truncated": (CV_GOOD[:CV_GOOD.index("rows: 5") + 7], "distortion_coefficients is not a"),
    "truncated_in_matrix": (CV_GOOD[:CV_GOOD.index("242.7")], "not a readable OpenCV"),
    "scalar_document": ("%YAML:1.0\n--- 5\n", "not a readable OpenCV"),
    "scalar_matrix": ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                      "camera_matrix: 5\n", "camera_matrix is not an !!opencv-matrix"),
    "string_matrix": ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                      "camera_matrix: abc\n", "camera_matrix is not an !!opencv-matrix"),
    "wrong_size": (CV_GOOD.replace("rows: 3\n   cols: 3", "rows: 2\n   cols: 2", 1)
                   .replace(K_DATA, "data: [1., 2., 3., 4.]"), "camera_matrix is 2x2"),
    "data_count": (CV_GOOD.replace(K_DATA, "data: [1., 2., 3., 4.]"),
                   "camera_matrix is not a valid !!opencv-matrix"),
    "bad_dt": (CV_GOOD.replace("dt: d", "dt: zz", 1), "not a valid !!opencv-matrix"),
    "width_string": (CV_GOOD.replace("image_width: 640", "image_width: abc"),
                     "image_width is not a number"),
    "width_list": (CV_GOOD.replace("image_width: 640", "image_width: [1, 2]"),
                   "image_width is not a number"),
    "width_inf": (CV_GOOD.replace("image_width: 640", "image_width: .inf"),
                  "image_width = inf is not an integer"),
    "distortion_3x3": (CV_GOOD.replace("rows: 5\n   cols: 1", "rows: 3\n   cols: 3")
                       .replace("data: [ -0.12, 0.03, 5.0e-04, -4.0e-04, 1.0e-03 ]",
                                "data: [0., 0., 0., 0., 0., 0., 0., 0., 0.]"),
                       "distortion_coefficients is 3x3"),
    "empty": ("%YAML:1.0\n", "expected a mapping with camera_matrix"),
}


@pytest.mark.parametrize("name", sorted(CV_BAD))
def test_bad_opencv_calibration_files(tmp_path: Path, name: str) -> None:
    """Before: cv2.error or SystemError (or, for a string width, 1.8e308 px)."""
    text, words = CV_BAD[name]
    path = _write(tmp_path, "calib.yaml", text)
    with pytest.raises(ParamError) as exc:
        load_calibration(path)
    assert str(exc.value).startswith(f"{path}: ") and words in str(exc.value)
    assert len(str(exc.value)) < 400


def test_binary_opencv_calibration_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    for i in range(20):
        path = _write(tmp_path, f"b{i}.yaml", b"%YAML:1.0\n" + rng.bytes(300))
        with pytest.raises(ParamError, match=f"b{i}.yaml: "):
            load_calibration(path)


def test_opencv_matrix_without_cols_does_not_corrupt_the_heap(tmp_path: Path) -> None:
    """Found by the fuzzer: OpenCV 5.1's FileNode.mat() of an !!opencv-matrix with rows but no
    cols corrupts the heap (``free(): invalid pointer``, the process dies later). The loader
    checks the node itself first. In a child process with glibc's malloc checks, so a
    regression kills the child, not the test run."""
    path = _write(tmp_path, "calib.yaml", CV_GOOD.replace("   cols: 3\n", "", 1))
    code = ("import sys\nfrom lettuce_harvester.params import ParamError\n"
            "from lettuce_harvester.perception.camera_model import load_calibration\n"
            "for _ in range(5):\n    try:\n        load_calibration(sys.argv[1])\n"
            "    except ParamError as exc:\n        msg = str(exc)\nprint(msg)\n")
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MALLOC_CHECK_": "3"}
    debug = Path("/usr/lib/x86_64-linux-gnu/libc_malloc_debug.so.0")
    if debug.exists():
        env["LD_PRELOAD"] = str(debug)
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr[-500:]
    assert "camera_matrix is not a valid !!opencv-matrix ('cols' must be an integer)" in \
        done.stdout


def test_opencv_file_that_is_not_utf8(tmp_path: Path) -> None:
    """Found by the fuzzer: OpenCV hands back the bytes of a bad 'dt' (UnicodeDecodeError)."""
    path = _write(tmp_path, "calib.yaml", CV_GOOD.encode().replace(b"dt: d", b"dt: \x8c(d", 1))
    with pytest.raises(ParamError, match=r"calib\.yaml: calibration file is not UTF-8"):
        load_calibration(path)


@pytest.mark.parametrize("text", ["!!float ''", "!!float", "!!int ''", "!!int 0x", "2024-13-01",
                                  "!!binary x", "!!timestamp 2024-02-30"])
def test_scalars_the_yaml_constructor_cannot_convert(text: str) -> None:
    """Found by the fuzzer: ``!!float ''`` raised IndexError inside PyYAML."""
    with pytest.raises(ParamError, match=r"^--set: value of 'mpc.q': not valid YAML"):
        parse_overrides([f"mpc.q={text}"])


def test_good_opencv_calibration_still_loads(tmp_path: Path) -> None:
    intr = load_calibration(_write(tmp_path, "calib.yaml", CV_GOOD))
    assert (intr.width_px, intr.fx, intr.k1) == (640, 612.5, -0.12)


# ------------------------------------------------------------------- 5. quieter defects


def test_set_errors_name_set_not_the_params_file() -> None:
    for item, words in (("mpc.switch_penalty=abc", "mpc.switch_penalty = 'abc' is not a "
                         "number"), ("mpc.nonsense=1", "unknown parameter 'mpc.nonsense'")):
        with pytest.raises(ParamError) as exc:
            load_controller_config(CONFIG / "mpc.yaml", overrides=[item])
        assert str(exc.value).startswith("--set: ") and words in str(exc.value)
        assert "mpc.yaml" not in str(exc.value)
    with pytest.raises(ParamError) as exc:
        load_sim_config(None, ["sim.end_margin_m=-1"])
    assert str(exc.value).startswith("--set: sim.end_margin_m")


def test_cross_field_errors_with_set_name_both() -> None:
    with pytest.raises(ParamError, match=r"mpc\.yaml \+ --set: .*horizon_steps in \[1, 16\]"):
        load_controller_config(CONFIG / "mpc.yaml",
                               overrides=["mpc.solver=enumeration", "mpc.horizon_steps=20"])


def test_non_utf8_files_name_the_file(tmp_path: Path) -> None:
    latin1 = "caf\xe9".encode("latin-1")
    path = _write(tmp_path, "f.yaml", b"lettuce: [[0, 1]]\nname: " + latin1 + b"\n")
    with pytest.raises(FieldError, match=r"f\.yaml: field file is not UTF-8 text \(byte 0xe9"):
        load_field(path)
    path = _write(tmp_path, "p.yaml", MPC_HEAD.encode() + b"    # " + latin1 + b"\n")
    with pytest.raises(ParamError, match=r"p\.yaml: parameters file is not UTF-8"):
        load_controller_config(path)
    path = _write(tmp_path, "cam.yaml", b"width: 640 # " + latin1 + b"\n")
    with pytest.raises(ParamError, match=r"cam\.yaml: calibration file is not UTF-8"):
        load_calibration(path)


def test_scientific_notation_is_a_number_where_a_number_is_expected(tmp_path: Path) -> None:
    """YAML 1.1 reads ``1e1`` as a string; where a float is expected it is the number 10."""
    cfg = load_controller_config(CONFIG / "mpc.yaml",
                                 overrides=["mpc.switch_penalty=1e1", "mpc.q=[1.5E+1, 1e1]"])
    assert cfg.mpc.switch_penalty == 10.0 and cfg.mpc.q == [15.0, 10.0]
    path = _write(tmp_path, "p.yaml", MPC_HEAD + "    mpc:\n      control_period_s: 5e-2\n")
    assert load_controller_config(path).mpc.control_period_s == 0.05
    fld = field_from_dict({"lettuce": [["1e-1", "2e0"]],
                           "conditions": {"detection_noise": "5e-3"}}, "row.yaml")
    assert fld.lettuce.tolist() == [[0.1, 2.0]] and fld.conditions.detection_noise == 0.005
    with pytest.raises(ParamError, match="is not an integer"):  # ints stay integers
        load_controller_config(CONFIG / "mpc.yaml", overrides=["mpc.horizon_steps=1e1"])
    with pytest.raises(ParamError, match="is not a number"):  # not every string
        load_controller_config(CONFIG / "mpc.yaml", overrides=["mpc.switch_penalty=e5"])
    sim = load_sim_config(None, ["sim.field_file=1e6"])  # a string parameter stays a string
    assert sim.sim.field_file == "1e6"


ROS_STANDARD = ("/**:\n  ros__parameters:\n    use_sim_time: true\n"
                "    qos_overrides:\n      /odom:\n        subscription:\n          depth: 5\n")


def test_ros_wildcard_section_with_use_sim_time(tmp_path: Path) -> None:
    """A ``/**`` section setting use_sim_time (as ROS launch files do) is accepted by every
    loader; an unknown key in one of our groups is still refused, wherever it is."""
    mpc = _write(tmp_path, "mpc.yaml", ROS_STANDARD + (CONFIG / "mpc.yaml").read_text())
    assert load_controller_config(mpc) == ControllerConfig()
    sim = _write(tmp_path, "sim.yaml", ROS_STANDARD + (CONFIG / "sim_vehicle.yaml").read_text())
    assert load_sim_config(sim) == SimConfig()
    can = _write(tmp_path, "can.yaml", ROS_STANDARD + (CONFIG / "can_bridge.yaml").read_text())
    assert load_bridge_config(can) == load_bridge_config(CONFIG / "can_bridge.yaml")
    from lettuce_harvester.nodes.camera_core import camera_groups

    cam = _write(tmp_path, "cam.yaml", ROS_STANDARD + (CONFIG / "camera.yaml").read_text())
    assert load_camera_model(cam, known_groups=camera_groups()) == \
        load_camera_model(CONFIG / "camera.yaml", known_groups=camera_groups())
    bad = _write(tmp_path, "bad.yaml", "/**:\n  ros__parameters:\n    use_sim_time: true\n"
                 "    mpc: {nonsense: 1}\n" + (CONFIG / "mpc.yaml").read_text())
    with pytest.raises(ParamError, match=r"bad\.yaml: unknown parameter 'mpc.nonsense'"):
        load_controller_config(bad)
    other = _write(tmp_path, "other.yaml", "/**:\n  ros__parameters:\n    use_fake_time: 1\n"
                   + (CONFIG / "mpc.yaml").read_text())
    with pytest.raises(ParamError, match="unknown parameter 'use_fake_time'"):
        load_controller_config(other)


def test_one_actuator_latency_limit() -> None:
    """The field, the ECU emulator behind --can virtual and the controller share one limit."""
    ecu = {s.name: s for s in specs(EcuParams)}["switching_delay_s"]
    mpc = {s.name: s for s in specs(MpcParams)}["actuator_delay_s"]
    assert ecu.hi == mpc.hi == MAX_ACTUATOR_LATENCY_S
    fld = field_from_dict({"lettuce": [[0, 1]],
                           "conditions": {"actuator_latency": MAX_ACTUATOR_LATENCY_S}})
    assert fld.conditions.actuator_latency == MAX_ACTUATOR_LATENCY_S
    EcuParams(switching_delay_s=MAX_ACTUATOR_LATENCY_S)  # validated by the emulator:
    from lettuce_harvester.can.config import EcuConfig

    EcuConfig(ecu=EcuParams(switching_delay_s=MAX_ACTUATOR_LATENCY_S)).validated("test")
    with pytest.raises(FieldError, match=r"actuator_latency.*\[0\.0, 2\.0\]"):
        field_from_dict({"lettuce": [[0, 1]], "conditions": {"actuator_latency": 2.01}})


def test_can_virtual_runs_a_field_with_a_long_latency() -> None:
    """Before: --can virtual refused a latency over 1.0 s that the field accepted, and over
    ~0.2 s the bridge latched a track fault (the status lags the command by the latency):
    the run never steered. Now it matches the direct actuators."""
    from lettuce_harvester.sim.runner import simulate
    from lettuce_harvester.sim.scenarios import scenario

    base = scenario("paper")
    fld = dataclasses.replace(base, conditions=dataclasses.replace(base.conditions,
                                                                   actuator_latency=0.5))
    direct = simulate(fld, ControllerConfig(), SimConfig())
    virtual = simulate(fld, ControllerConfig(), SimConfig(sim=SimParams(actuators="virtual")))
    assert virtual.metrics["complete"] and direct.metrics["complete"]
    assert virtual.metrics["max_abs_d_lc"] == pytest.approx(direct.metrics["max_abs_d_lc"],
                                                            abs=1.0)
