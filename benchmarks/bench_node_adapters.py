"""Per-message overhead of the ROS adapters' conversions (no ROS needed).

    python benchmarks/bench_node_adapters.py [--repeat 2000] [--rclpy]

Times each conversion the nodes do per message, in microseconds per message (median of
``--repeat`` runs after a warm-up), with rosbags' ROS 2 Jazzy message classes (dataclasses,
numpy ``uint8[]``): a 640x480 bgr8 image to numpy and back, a PoseArray of 10 heads to
Detections points and back, Odometry to the core Pose and back, a 14-pose nav_msgs/Path, an
Int8 command, a DiagnosticArray. For scale it also prints the work the message feeds: one
LettuceDetector frame and one MPC solve. ``--rclpy`` uses the generated rclpy classes instead
(needs a sourced ROS 2 install); their constructors check every field, so they cost more.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.nodes.diagnostics import DiagStatus


def per_message_us(fn: Callable[[], Any], repeat: int) -> float:
    """Median wall time of ``fn`` in microseconds over ``repeat`` calls (after warm-up)."""
    for _ in range(min(50, repeat)):
        fn()
    samples = []
    batch = 10
    for _ in range(max(1, repeat // batch)):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return 1e6 * statistics.median(samples)


def factory(use_rclpy: bool) -> Any:
    if use_rclpy:
        from lettuce_harvester.nodes.ros_common import RclpyFactory

        return RclpyFactory()
    return cv.RosbagsFactory()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    ap.add_argument("--rclpy", action="store_true", help="use the rclpy message classes")
    args = ap.parse_args(argv)
    F = factory(args.rclpy)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    img_msg = cv.array_to_image(F, image, "bgr8", 1.0, "camera")
    rgb_msg = cv.array_to_image(F, image, "rgb8", 1.0, "camera")
    heads = np.column_stack((rng.uniform(-0.15, 0.15, 10), rng.uniform(0.93, 1.35, 10)))
    pa_msg = cv.detections_to_pose_array(F, heads, 1.0)
    pose = Pose(0.3, -1.35, 0.02)
    odom_msg = cv.pose_to_odometry(F, pose, 1.0, 0.06, 0.0)
    path_pts = np.column_stack((np.full(14, 0.3), np.linspace(-1.35, 1.0, 14)))
    status = DiagStatus("mpc_controller: controller", 0, "tracking", "harvester",
                        {f"key_{i}": str(i) for i in range(30)})

    def image_to_numpy() -> None:
        arr, enc = cv.image_to_array(img_msg)
        np.ascontiguousarray(cv.to_bgr(arr, enc))  # what the detector gets

    def rgb_to_bgr() -> None:
        arr, enc = cv.image_to_array(rgb_msg)
        np.ascontiguousarray(cv.to_bgr(arr, enc))

    def rgb_to_bgr_cv2() -> None:
        from lettuce_harvester.nodes.camera_core import as_bgr8

        arr, enc = cv.image_to_array(rgb_msg)
        as_bgr8(arr, enc)

    cases: list[tuple[str, Callable[[], Any]]] = [
        ("Image 640x480 bgr8 -> numpy (BGR, contiguous)", image_to_numpy),
        ("Image 640x480 rgb8 -> numpy (BGR, numpy copy)", rgb_to_bgr),
        ("Image 640x480 rgb8 -> BGR (cv2, camera_node)", rgb_to_bgr_cv2),
        ("numpy 640x480x3 -> Image bgr8", lambda: cv.array_to_image(F, image, "bgr8", 1.0)),
        ("PoseArray (10 heads) -> Detections points", lambda: cv.pose_array_to_points(pa_msg)),
        ("Detections points (10) -> PoseArray", lambda: cv.detections_to_pose_array(F, heads,
                                                                                      1.0)),
        ("Odometry -> Pose", lambda: cv.odometry_to_pose(odom_msg)),
        ("Pose -> Odometry", lambda: cv.pose_to_odometry(F, pose, 1.0, 0.06, 0.0)),
        ("Path (14 poses, N = 13) build", lambda: cv.path_msg(F, path_pts, 1.0, 1.0)),
        ("TrackCommand -> Int8", lambda: cv.command_to_int8(F, 2)),
        ("DiagnosticArray (30 values) build", lambda: cv.diagnostic_array(F, 1.0, [status])),
    ]
    backend = "rclpy" if args.rclpy else "rosbags 0.11.9 (ROS 2 Jazzy types)"
    print(f"adapter conversions, {backend}, median of {args.repeat} runs")
    print(f"{'conversion':<48} {'us/msg':>10}")
    results = {}
    for name, fn in cases:
        results[name] = per_message_us(fn, args.repeat if "640" not in name else
                                       max(20, args.repeat // 20))
        print(f"{name:<48} {results[name]:>10.1f}")

    # for scale: the work behind the messages
    from lettuce_harvester.control.config import load_controller_config, make_controller
    from lettuce_harvester.control.detections import Detections

    ctrl = make_controller(load_controller_config(), keep_solve_times=False)
    t = [0.0]

    def mpc_step() -> None:
        t[0] += 0.04
        ctrl.step(t[0], Pose(0.3, -1.35 + 0.0024 * t[0] / 0.04, 0.0),
                  Detections(t[0], np.array([[0.0, 1.1]])))

    mpc_us = per_message_us(mpc_step, 200)
    print(f"{'(for scale) one MPC step (paper defaults)':<48} {mpc_us:>10.1f}")
    try:
        from lettuce_harvester.perception.detector import LettuceDetector
        from lettuce_harvester.sim.camera_render import SceneRenderer
        from lettuce_harvester.sim.scenarios import paper

        frame = SceneRenderer(paper(), seed=0).render(Pose(0.3, 0.2, 0.0)).image
        det = LettuceDetector()
        det_us = per_message_us(lambda: det.detect(frame, "bgr8"), 40)
        print(f"{'(for scale) one LettuceDetector frame':<48} {det_us:>10.1f}")
        share = results["Image 640x480 bgr8 -> numpy (BGR, contiguous)"] / det_us
        print(f"image conversion = {100 * share:.2f} % of the detection it feeds")
    except ImportError as exc:  # OpenCV missing
        print(f"(detector timing skipped: {exc})")
    period_us = 40_000.0
    per_period = (results["PoseArray (10 heads) -> Detections points"]
                  + results["Odometry -> Pose"] + results["TrackCommand -> Int8"]
                  + 2 * results["Path (14 poses, N = 13) build"])
    print(f"mpc_controller adapter work per 40 ms period: {per_period:.0f} us "
          f"({100 * per_period / period_us:.2f} % of the period)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
