# CAN bridge and actuator-ECU emulator parameters (ROS 2 params file; times in seconds).
# Schema, ranges and meaning: lettuce_harvester/can/config.py. Frames: config/harvester.dbc.
# On the harvester: interface socketcan, channel can0 (bit rate set with
#   ip link set can0 up type can bitrate 500000 restart-ms 100).
# The simulator (CanActuators) overrides bus with interface virtual and a private channel.
# virtual buses only connect objects inside one process. For separate processes on one machine
# without vcan: interface remote, channel ws://127.0.0.1:54701/, through `ros2 run
# lettuce_harvester can_hub` (python-can-remote on loopback; sim.launch.py starts it).
# udp_multicast is refused: its frames go out through the LAN interface.
can_bridge:
  ros__parameters:
    bus:
      interface: socketcan
      channel: can0
      bitrate: 500000
      receive_own_messages: false
      send_timeout_s: 0.005
      max_consecutive_send_errors: 3
      reconnect_initial_s: 0.1
      reconnect_max_s: 5.0
    bridge:
      period_s: 0.04              # cyclic TRACK_CMD, also sent at once on change
      watchdog_periods: 3         # no fresh command for 3 * 0.04 s -> STOP
      status_timeout_s: 0.25      # no valid TRACK_STATUS for this long -> STOP (STATUS_LOST)
      mismatch_tolerance_s: 0.2   # tracks differ from the command longer -> TRACK_FAULT latched
      require_status: true        # drive only while the ECU is heard; false: bench without ECU
      min_dwell_s: 0.0            # relay protection between command changes; 0 = off
      max_counter_delta: 1        # status alive counter: 1 = reject every skip
      log_throttle_s: 5.0

ecu_emulator:
  ros__parameters:
    bus:
      interface: virtual
      channel: harvester
      bitrate: 500000
      receive_own_messages: false
      send_timeout_s: 0.005
      max_consecutive_send_errors: 3
      reconnect_initial_s: 0.1
      reconnect_max_s: 5.0
    ecu:
      switching_delay_s: 0.0      # ideal relays (identical to the direct path); real ~0.015
      watchdog_timeout_s: 0.2     # no valid TRACK_CMD -> both relays open
      status_period_s: 0.04
      status_on_change: true
      max_counter_delta: 1
