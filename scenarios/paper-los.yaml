# scenarios/paper.yaml with every UAV in line of sight for the whole flight: the same
# emitter route, UAV loops, seeds, navigation errors and estimator settings, but only LOS
# DFSs (Gaussian, 0.3 Hz). The LOS-only benchmark of the factor graph against the PCRLB
# (docs/graph.md). The NLOS/OLOS error settings are kept from paper.yaml and never used.
# Fields: docs/scenario.md.
name: paper-los
seed: 2026
runs: 20
carrier_hz: 900.0e+6
duration_s: 400

emitter:
  altitude_m: 1.5
  route:
    waypoints_m: [[1000, 1500], [1000, 1800], [1300, 1800], [1300, 2100]]
    speed_mps: 1.5
    pauses:
      - {at_waypoint: 0, duration_s: 40}
      - {at_waypoint: 1, duration_s: 60}
      - {at_waypoint: 2, duration_s: 60}

# Each UAV flies a hexagonal search loop of its own radius around the area.
uavs:
  - id: U1
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[979, 1330], [658, 1713], [829, 2183], [1321, 2270], [1642, 1887], [1471, 1417], [979, 1330], [658, 1713], [829, 2183], [1321, 2270], [1642, 1887], [1471, 1417], [979, 1330], [658, 1713], [829, 2183], [1321, 2270], [1642, 1887], [1471, 1417], [979, 1330], [658, 1713], [829, 2183], [1321, 2270], [1642, 1887], [1471, 1417]]
    schedule:
      - {state: LOS, until_s: 400}
  - id: U2
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250]]
    schedule:
      - {state: LOS, until_s: 400}
  - id: U3
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350]]
    schedule:
      - {state: LOS, until_s: 400}
  - id: U4
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280]]
    schedule:
      - {state: LOS, until_s: 400}
  - id: U5
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413]]
    schedule:
      - {state: LOS, until_s: 400}

propagation:
  model: schedule

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 10.0
    bias_correlation_s: 60
    outlier_probability: 0.05
    outlier_sigma_hz: 20
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 25
    shadowing_sigma_db: 2
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  motion: cv
  accel_sigma: 0.1
  ekf:
    initial_speed_sigma_mps: 2.0
  windowed:
    window: 20
    max_position_std_m: 1000
