"""camera_node: camera images -> lettuce head centres on the ground (vehicle frame).

Interface (frames and units: ``nodes.conversions``; full table: docs/ros_interface.md):

* subscribes ``camera/image_raw`` (sensor_msgs/Image: bgr8, rgb8, mono8, bgra8, rgba8;
  sensor-data QoS); another encoding is refused, counted and logged throttled. With
  ``node.image_transport: compressed`` it subscribes ``camera/image_raw/compressed``
  (sensor_msgs/CompressedImage, jpeg or png, decoded with cv2.imdecode) instead; a frame that
  does not decode is counted (``compressed_decode``) and dropped. mono8 is
  accepted but carries no colour, so the excess-green segmentation finds no heads (counted as
  ``mono_frames``). Optionally ``camera/camera_info`` (sensor_msgs/CameraInfo) replaces the
  intrinsics when ``node.use_camera_info`` is true (the mounting stays the parameters').
* publishes ``lettuce/detections`` (geometry_msgs/PoseArray, frame ``node.frame_id`` =
  base_link, REP-103, stamp = the image's stamp copied exactly, sensor-data QoS), one message
  per accepted frame, empty when no head is seen. A frame the detector refuses (black,
  saturated, wrong size...) publishes nothing: "could not see" is not "nothing there", and
  the controller's stale-detections timeout decides. ``lettuce/heads``
  (sensor_msgs/PointCloud2, same frame, stamp and order): per head x, y (REP-103, m), z,
  radius (m), confidence, visible_fraction, u, v (px) and ``at_border`` (uint8: the ball is
  cut by the image border), see ``conversions.heads_to_point_cloud``.
  ``lettuce/debug_image`` (bgr8 with the heads marked) only while someone subscribes;
  ``diagnostics``.
* TF (static, ``/tf_static``, with ``node.publish_tf``): ``base_link -> camera_link`` from the
  ``mounting.*`` parameters and ``camera_link -> camera_optical_frame`` (REP-103 optical
  frame: x right, y down, z along the axis: the frame images are in).

Images of another size than the calibrated one are processed with intrinsics scaled to it.
Tracking over frames happens in mpc_controller (it has the odometry to move the heads into the
field frame). Parameter changes apply from the next frame; a new
``node.diagnostics_period_s`` re-creates the diagnostics timer at once; ``node.log_throttle_s``
is read-only (start-up only).
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from ..params import ParamError
from . import conversions as cv
from .camera_core import (
    CameraCore,
    CameraNodeConfig,
    camera_config_from_flat,
    camera_groups,
    debug_overlay,
)
from .node_params import CAMERA_READ_ONLY, ParamTable
from .ros_common import DEFAULT_QOS, SENSOR_QOS, RclpyFactory, StaticFrames, now_s, run
from .ros_params import NodeParameters

NODE_NAME = "camera_node"


class CameraNode(Node):
    """The lettuce detector as a ROS 2 node; ``node_kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.factory = RclpyFactory()
        self.params = NodeParameters(self, ParamTable(camera_groups(), camera_config_from_flat),
                                     self._apply, read_only=CAMERA_READ_ONLY)
        config = self.params.declare()
        self.core = CameraCore(config)
        self._throttle_s = config.node.log_throttle_s
        self.det_pub = self.create_publisher(PoseArray, "lettuce/detections", SENSOR_QOS)
        self.heads_pub = self.create_publisher(PointCloud2, "lettuce/heads", SENSOR_QOS)
        self.debug_pub = self.create_publisher(Image, "lettuce/debug_image", SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", DEFAULT_QOS)
        self._image_sub: Any = None
        self._transport = ""
        self._subscribe_images(config.node.image_transport)
        self._static_tf = StaticFrames(self)
        self._tf_sent: Any = None
        self._send_static_tf()
        self.create_subscription(CameraInfo, "camera/camera_info", self._on_info, SENSOR_QOS)
        self._diag_period_s = config.node.diagnostics_period_s
        self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)
        w, h = config.camera.size
        self.get_logger().info(f"detecting lettuce heads in {w}x{h} frames from "
                               f"{self._image_sub.topic_name} ({self._transport})")

    def _subscribe_images(self, transport: str) -> None:
        """``raw``: camera/image_raw (Image); ``compressed``: camera/image_raw/compressed
        (CompressedImage, as image_transport's compressed plugin publishes)."""
        if transport == self._transport:
            return
        if self._image_sub is not None:
            self.destroy_subscription(self._image_sub)
        if transport == "compressed":
            self._image_sub = self.create_subscription(
                CompressedImage, "camera/image_raw/compressed", self._on_compressed, SENSOR_QOS)
        else:
            self._image_sub = self.create_subscription(Image, "camera/image_raw",
                                                       self._on_image, SENSOR_QOS)
        self._transport = transport

    def _send_static_tf(self) -> None:
        """base_link -> camera_link -> camera_optical_frame from mounting.* (static; sent
        again when the mounting or a frame name changes)."""
        cfg = self.core.config
        key = (cfg.node.publish_tf, cfg.node.frame_id, cfg.node.camera_frame,
               cfg.node.optical_frame, cfg.camera.mounting)
        if not cfg.node.publish_tf or key == self._tf_sent:
            return
        self._tf_sent = key
        stamp = self.get_clock().now().to_msg()
        self._static_tf.send([cv.transform_stamped(self.factory, tf, stamp)
                              for tf in cv.camera_transforms(cfg.camera.mounting,
                                                             cfg.node.frame_id,
                                                             cfg.node.camera_frame,
                                                             cfg.node.optical_frame)])

    def _apply(self, config: CameraNodeConfig) -> None:
        """Post-set: the next frame uses the new parameters; a new diagnostics period
        re-creates its timer."""
        self.core.set_config(config)
        self._subscribe_images(config.node.image_transport)
        self._send_static_tf()
        if config.node.diagnostics_period_s != self._diag_period_s:
            self.destroy_timer(self._diag_timer)
            self._diag_period_s = config.node.diagnostics_period_s
            self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)

    def _on_info(self, msg: CameraInfo) -> None:
        if not self.core.config.node.use_camera_info:
            return
        try:
            self.core.set_camera_info(cv.camera_info_to_dict(msg))
        except (ParamError, ValueError, TypeError) as exc:
            self.core.reject("camera_info")
            self.get_logger().warning(f"ignored camera/camera_info: {exc}",
                                      throttle_duration_sec=self._throttle_s)

    def _on_image(self, msg: Image) -> None:
        try:
            image, encoding = cv.image_to_array(msg)
        except cv.ConversionError as exc:
            self.core.reject(exc.reason)
            self.get_logger().warning(f"refused camera/image_raw: {exc}",
                                      throttle_duration_sec=self._throttle_s)
            return
        self._detect(msg, image, encoding)

    def _on_compressed(self, msg: CompressedImage) -> None:
        try:
            image, encoding = cv.compressed_to_array(msg)
        except cv.ConversionError as exc:
            self.core.reject(f"compressed_{exc.reason}")
            self.get_logger().warning(f"refused camera/image_raw/compressed: {exc}",
                                      throttle_duration_sec=self._throttle_s)
            return
        self._detect(msg, image, encoding)

    def _detect(self, msg: Any, image: Any, encoding: str) -> None:
        frame = self.core.process(image, encoding, cv.stamp_to_s(msg.header.stamp))
        if frame.error is not None:
            self.get_logger().warning(f"frame refused by the detector ({frame.error}); "
                                      "no detections published for it",
                                      throttle_duration_sec=self._throttle_s)
            return
        self.det_pub.publish(cv.detections_to_pose_array(
            self.factory, frame.points, msg.header.stamp, self.core.config.node.frame_id))
        self.heads_pub.publish(cv.heads_to_point_cloud(
            self.factory, frame.heads, msg.header.stamp, self.core.config.node.frame_id))
        if (self.core.config.node.publish_debug_image
                and self.debug_pub.get_subscription_count() > 0):
            overlay = debug_overlay(cv.to_bgr(image, encoding), frame.heads)
            self.debug_pub.publish(cv.array_to_image(self.factory, overlay, "bgr8",
                                                     msg.header.stamp, msg.header.frame_id))

    def _on_diagnostics(self) -> None:
        status = self.core.diagnostics(self.get_name())
        self.diag_pub.publish(cv.diagnostic_array(self.factory, now_s(self), [status]))


def main(args: list[str] | None = None) -> None:
    """``ros2 run lettuce_harvester camera_node [--ros-args --params-file ...]``."""
    run(CameraNode, args)


if __name__ == "__main__":
    main()
