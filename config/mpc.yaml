# MPC controller node parameters; also read by `lettuce-harvester simulate --params`.
# Every value is range-checked at load (`lettuce-harvester params` lists ranges and meanings).
# Defaults are the paper's (Sec. 4.1, Table 2) plus the tuned switching penalty and our crossing cost.
mpc_controller:
  ros__parameters:
    vehicle:
      track_gauge_m: 1.35        # D_t, m
      harvest_offset_m: 0.93     # D_h: vehicle centre to harvest unit tip, m
      harvest_width_m: 0.05      # b_h, m
      v_on_mps: 0.06             # crawler speed when on, m/s
    window:                      # camera ground coverage ahead of the tip
      length_m: 0.42             # l_c, m
      width_m: 0.3               # b_c, m
      offset_m: 0.0              # tip to the window's near edge, m
    mpc:
      policy: mpc                # mpc | onoff (paper law 1) | onoff-deadband (law 2)
      control_period_s: 0.04     # Delta t, s
      horizon_s: 13.0            # T, s
      horizon_steps: 13          # N_tau
      q: [15.0, 10.0]            # Q = diag (eq. 34)
      s_f: [1.0, 0.1]            # S_f = diag (eq. 33)
      cost: crossing             # crossing (tip error at the heads' crossings + beta eq. 30) | reference (eq. 30)
      crossing_weight: 5000.0    # w_c, 1/m^2: weight of the nearest head's crossing error (cost: crossing)
      crossing_far_weight: 0.0   # the other visible heads' weight relative to w_c
      crossing_reference_scale: 1.0  # beta: eq. (30)'s weight in the crossing cost (regulariser)
      first_input: auto          # hold the first input: step (Delta tau) | period (Delta t) | auto
      switch_penalty: 0.2        # lambda per unit |d mu2|; 0 = the paper's cost
      solver: sphere             # sphere (exact) | neighbourhood (paper) | enumeration
      time_budget_s: 0.02        # per solve, s
      max_nodes: 2000            # sphere decoder node budget per solve (bounds its time)
      actuator_delay_s: 0.0      # command-to-track latency to predict over, s
      max_blind_distance_m: 1.5  # travel with no head in view before STOP, m
      max_lost_distance_m: 0.1   # travel with row-like heads in view, all refused -> STOP (row_lost), m
      max_reference_slope: 1.732 # bound on |tan| of the reference heading (60 deg)
    tracking:
      assoc_radius_m: 0.02       # a weed 2+ cm beside a head stays a track of its own
      confirm_hits: 8
      max_misses: 3
      max_misses_confirmed: 50
      smoothing_window: 50
      drop_behind_m: 0.1
      max_detections_per_frame: 64  # the nearest the tip are used; the rest counted, dropped
      max_tracks: 128            # beyond, the weakest unconfirmed tracks are dropped
    row_gate:
      gate_m: 0.1                # max distance of a new head from the predicted row, m
      off_grid_gate_m: 0.05      # ... for one off the spacing grid (spacing known), m
      wide_gate_m: 0.16          # ... for a head on the plant-spacing grid (step, sharp bend), m
      spacing_tolerance: 0.2     # "on the grid": within this fraction of a spacing
      initial_gate_m: 0.14       # ... of the first head from the tip's line, m
      history: 6                 # heads the row line is fitted to
      min_spacing_m: 0.12        # closer heads along the row: the one nearer the row wins
      switch_margin_m: 0.01      # hysteresis before an accepted head is replaced
      slope_prior_m2: 0.5
      bend_history: 5            # heads the bend (quadratic) prediction uses
      bend_memory_m: 0.5         # recency weighting of the bend prediction, m
      curvature_sigma_per_m: 2.0 # prior spread of the curvature, 1/m
      spacing_scatter_m: 0.01    # heads' scatter along the row about the spacing grid, m
      jitter_m: 0.01             # heads' lateral scatter assumed by the bend prediction, m
