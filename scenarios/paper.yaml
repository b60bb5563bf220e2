# Cooperative SDF in the spirit of Kelner, "Cooperative System of Emission Source
# Localization Based on SDF": five UAVs launched together fan out over a city and
# search around the area where a vehicle-borne emitter drives in stop-and-go
# traffic, transmitting on a known carrier. The propagation to each UAV switches
# between LOS/OLOS and NLOS on a per-UAV schedule (the paper's Fig. 3); NLOS DFSs
# carry a slowly varying bias, more noise and gross outliers. Each UAV estimates
# the emitter from its last 20 DFSs (one per 1 s). Fields: docs/scenario.md.
name: paper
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
      - {state: LOS, until_s: 150}
      - {state: OLOS, until_s: 200}
      - {state: LOS, until_s: 300}
      - {state: NLOS, until_s: 330}
      - {state: LOS, until_s: 360}
  - id: U2
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250], [492, 1561], [1028, 1111], [1686, 1350], [1808, 2039], [1272, 2489], [614, 2250]]
    schedule:
      - {state: NLOS, until_s: 60}
      - {state: LOS, until_s: 130}
      - {state: NLOS, until_s: 190}
      - {state: OLOS, until_s: 280}
      - {state: NLOS, until_s: 310}
      - {state: LOS, until_s: 360}
  - id: U3
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350], [371, 2250], [1150, 2700], [1929, 2250], [1929, 1350], [1150, 900], [371, 1350]]
    schedule:
      - {state: NLOS, until_s: 120}
      - {state: OLOS, until_s: 160}
      - {state: NLOS, until_s: 260}
      - {state: LOS, until_s: 290}
      - {state: NLOS, until_s: 360}
  - id: U4
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280], [1450, 1280], [1750, 1800], [1450, 2320], [850, 2320], [550, 1800], [850, 1280]]
    schedule:
      - {state: NLOS, until_s: 80}
      - {state: LOS, until_s: 140}
      - {state: NLOS, until_s: 200}
      - {state: LOS, until_s: 250}
      - {state: OLOS, until_s: 290}
      - {state: NLOS, until_s: 360}
  - id: U5
    start_m: [500, 800]
    altitude_m: 300
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413], [1938, 1661], [1424, 1048], [636, 1187], [362, 1939], [876, 2552], [1664, 2413]]
    schedule:
      - {state: NLOS, until_s: 100}
      - {state: OLOS, until_s: 130}
      - {state: NLOS, until_s: 230}
      - {state: LOS, until_s: 270}
      - {state: NLOS, until_s: 360}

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
