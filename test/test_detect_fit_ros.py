"""camera_node reads a file written by detect-fit through ``--ros-args --params-file`` (as
``ros2 run lettuce_harvester camera_node --ros-args --params-file camera_fitted.yaml``):
the node's detector parameters, the fitted ball-score weights among them, equal the file's
(needs rclpy)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from lettuce_harvester.perception.camera_model import CameraModel
from lettuce_harvester.perception.detector import DetectorParams, load_camera_config
from lettuce_harvester.perception.fit import params_document

rclpy = pytest.importorskip("rclpy", reason="rclpy not installed: ROS 2 Jazzy tests run on a "
                            "ROS machine")


def test_camera_node_takes_the_fitted_params_file(tmp_path: Path) -> None:
    """A params file as detect-fit writes it (other weights, sizes and a bool changed) loads
    into camera_node unchanged."""
    from rclpy.context import Context

    from lettuce_harvester.nodes.camera_node import CameraNode

    fitted = dataclasses.replace(DetectorParams(), ball_score_weights=[-0.75, 1.65, -0.5],
                                 ball_score_min=1.28, ball_score_max=1.48,
                                 head_diameter_min_m=0.07, head_diameter_max_m=0.132,
                                 rosette_fallback=False)
    path = tmp_path / "camera_fitted.yaml"
    path.write_text(yaml.safe_dump(params_document(CameraModel(), fitted), sort_keys=False))
    assert load_camera_config(path) == (CameraModel(), fitted)
    ctx = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx)
    try:
        node = CameraNode(context=ctx)
        try:
            assert node.core.config.detector == fitted
            assert node.core.config.camera == CameraModel()
            weights = node.get_parameter("detector.ball_score_weights").value
            assert list(weights) == [-0.75, 1.65, -0.5]
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
