# Simulated vehicle node parameters; also read by `lettuce-harvester simulate --sim-params`.
sim_vehicle:
  ros__parameters:
    sim:
      scenario: paper              # built-in row, used when field_file is empty
      field_file: ""               # a field YAML (config/fields/*.yaml schema)
      seed: 0
      camera: ideal                # ideal | rendered
      actuators: direct            # direct | virtual (CAN bridge + ECU emulator)
      latency_compensation: field  # field: controller knows the field's latency | params
      end_margin_m: 0.2            # m past the last head
      max_time_s: 0.0              # 0: automatic
    vehicle:                       # the true machine (may differ from the controller's model)
      track_gauge_m: 1.35
      harvest_offset_m: 0.93
      harvest_width_m: 0.05
      v_on_mps: 0.06
