"""Camera perception: camera model (pixel <-> ground), vegetation segmentation, head detection.

Entry points: ``camera_model.CameraModel`` / ``load_camera_model``, ``detector.LettuceDetector``
/ ``DetectorParams`` / ``load_camera_config`` (reads ``config/camera.yaml``).
"""
