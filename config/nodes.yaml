# The ROS adapters' own parameters (group `node`) for the four nodes; ROS 2 params file.
# The components' parameters stay in their files (mpc.yaml, camera.yaml, can_bridge.yaml,
# sim_vehicle.yaml); launch files pass this file after them. Schema, ranges and meaning:
# lettuce_harvester/nodes/node_params.py (`ros2 param describe <node> node.<name>`).
# Frames follow REP-103 on the wire (see lettuce_harvester/nodes/conversions.py). Times in s.
camera_node:
  ros__parameters:
    node:
      frame_id: "base_link"          # frame of lettuce/detections; parent of the camera TF
      image_transport: "raw"         # raw: camera/image_raw; compressed: .../compressed (jpeg/png)
      publish_tf: true               # static base_link -> camera_link -> camera_optical_frame
      camera_frame: "camera_link"    # camera body frame (x along the optical axis, z up)
      optical_frame: "camera_optical_frame"  # x right, y down, z along the axis (images)
      publish_debug_image: true      # lettuce/debug_image, only while subscribed
      use_camera_info: false         # true: intrinsics from camera/camera_info
      diagnostics_period_s: 1.0
      log_throttle_s: 5.0            # read at start-up

mpc_controller:
  ros__parameters:
    node:
      base_frame: "base_link"        # lettuce/detections must be in this frame
      odom_frame: "odom"             # odom and the published paths
      odom_timeout_s: 0.25           # older odometry -> STOP (stale_odom)
      detections_timeout_s: 0.5      # no detections message for this long -> STOP
      max_future_s: 0.1              # inputs stamped further ahead are refused
      clock_jump_s: 1.0              # ROS time jump (ahead of monotonic; any step back) -> STOP
      extrapolate_odom: true         # predict the pose to the control time
      publish_paths: true            # mpc/reference_path, mpc/predicted_path
      publish_heads: true            # mpc/heads (MarkerArray: accepted, refused, target)
      publish_odom_tf: false         # odom -> base_link from odom (the odometry source does it)
      publish_harvest_unit_tf: true  # static base_link -> harvest_unit (the tip)
      harvest_unit_frame: "harvest_unit"
      harvest_log_file: ""           # JSON Lines, one record per passed head; "" = no file
      harvest_tolerance_m: 0.01      # |estimated d_lc| above this: status off_centre
      diagnostics_period_s: 1.0
      log_throttle_s: 5.0            # read at start-up

can_bridge:
  ros__parameters:
    node:
      autostart: true                # configure + activate at start-up
      tick_period_s: 0.01            # bridge core tick (watchdog resolution)
      state_period_s: 0.04           # tracks/state publication period
      clock_jump_s: 1.0              # ROS time jump -> STOP until a command after it
      diagnostics_period_s: 1.0

sim_vehicle:
  ros__parameters:
    node:
      step_s: 0.04                   # odometry / camera period (simulated time)
      real_time_factor: 1.0          # simulated s per wall s (needs publish_clock if != 1)
      publish_clock: false           # /clock from 0 (others: use_sim_time)
      lockstep: false                # pace to the controller (deterministic runs)
      lockstep_timeout_s: 1.0        # wall time to wait for the controller per step
      can_interface: "virtual"       # ECU bus with sim.actuators = virtual
      can_channel: "harvester"
      camera_every_n_steps: 1
      truth_period_s: 1.0            # sim/lettuce_truth (wall)
      diagnostics_period_s: 1.0      # (wall)
      odom_frame: "odom"
      base_frame: "base_link"
      camera_frame: "camera_optical_frame"  # frame of camera/image_raw
      publish_tf: true               # odom -> base_link (true pose) with each odom message
