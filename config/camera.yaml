# Camera perception: intrinsics, mounting and head-detector thresholds (ROS 2 params file).
# Vehicle frame (base_link): x right, y forward, z up, metres; angles in radians.
# Defaults: 640x480, fx = fy = 630 px, straight down from 1.00 m at y = 1.14 m:
# FOV 53.9 x 41.7 deg, ground footprint x [-0.508, 0.508] m, y [0.759, 1.521] m, 1.59 mm/px,
# i.e. the paper's window (y 0.93-1.35 m, x +-0.15 m) with >= 0.17 m margin on every side.
# Loaded by lettuce_harvester.perception.detector.load_camera_config; test_perception_detector
# checks that these values equal the dataclass defaults.
camera_node:
  ros__parameters:
    intrinsics:
      width_px: 640
      height_px: 480
      fx: 630.0
      fy: 630.0
      cx: 319.5
      cy: 239.5
      k1: 0.0
      k2: 0.0
      p1: 0.0
      p2: 0.0
      k3: 0.0
      calibration_file: ""   # OpenCV %YAML:1.0 or ROS camera_info YAML; replaces the above
    mounting:
      x_m: 0.0
      y_m: 1.14
      height_m: 1.0
      pitch_rad: 1.5707963267948966   # pi/2: looking straight down
      yaw_rad: 0.0
    detector:
      work_width_px: 320
      vegetation_threshold_min: 0.05
      vegetation_threshold_max: 0.14
      anthocyanin_threshold: 0.04
      ball_score_min: 0.9
      ball_score_max: 1.1
      ball_score_weights: [0.6, -1.0, -0.35]   # r/g, saturation, ln(local contrast + 0.01)
      ball_score_hysteresis: 0.3
      pale_ratio_min: 0.55
      pale_ratio_max: 1.08
      head_diameter_min_m: 0.15
      head_diameter_max_m: 0.3
      ball_fraction_min: 0.33
      ball_fraction_max: 0.7
      min_circularity: 0.8
      min_solidity: 0.85
      max_elongation: 1.6
      min_leaf_ring: 0.6
      blanched_ratio_min: 0.0  # r/g above the leaves around (a yellow heart): 0 = off; try 0.08
      weak_ball_core_share: 0.0  # less of its disc found by the ball score: must lie inside its plant; 0 = off; try 0.7 with the above
      border_margin_px: 2
      border_min_visible: 0.3   # of the ball; a head half in the frame may show a third of its ball (parallax)
      border_min_confidence: 0.5   # a cut ball less than half inside (its centre may be outside) needs this
      occluded_min_visible: 0.7
      occluded_min_confidence: 0.6
      rim_min_contrast: 1.0
      rosette_fallback: true
      young_head_diameter_min_m: 0.10
      plant_overlap_max: 0.2
      stage_ratio_min: 0.45   # a candidate this much smaller than a ball on its plant is a leaf; 0 = off
      plant_centre_offset_max: 0.25   # a ball this far off the centre of its plant (alone on soil) is a leaf; 1 = off
      rosette_max_cover: 0.3
      min_confidence: 0.3
      head_height_m: 0.0   # m above the ground (growth stage); see the README's Limits
      normalise_illumination: true
      black_level: 6.0
      saturated_fraction: 0.5
      warn_interval_s: 5.0
