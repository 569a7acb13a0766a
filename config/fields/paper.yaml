# Built-in scenario 'paper' as a field file (lettuce-harvester simulate --field config/fields/paper.yaml).
# Field frame: x lateral (m, positive right), y along the row (m); start = vehicle centre x, y, theta.
start: [0.3, -1.35, 0.0]
lettuce:
  - [0.3, 0.15]
  - [0.32, 0.45]
  - [0.285, 0.75]
  - [0.33, 1.05]
  - [0.31, 1.35]
  - [0.275, 1.65]
  - [0.315, 1.95]
  - [0.29, 2.25]
  - [0.325, 2.55]
  - [0.3, 2.85]
weeds: []
conditions:
  detection_noise: 0.0
  false_positive_rate: 0.0
  slip:
  - 1.0
  - 1.0
  slip_period: 1.0
  actuator_latency: 0.0
