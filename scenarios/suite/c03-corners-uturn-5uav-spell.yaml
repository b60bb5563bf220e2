# Check half (the first case of issue #14). A vehicle at 12 m/s with right-angle corners, a 30 s
# stop and a U-turn, 5 UAVs at 1.5-3 km; about 35% NLOS including one 40 s all-NLOS spell
# (200-240 s), 18 dB below LOS with 3 dB shadowing (margins of about 14-22 dB); random-walk biases;
# unknown carrier offset (25 Hz, prior std 100 Hz).
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c03-corners-uturn-5uav-spell
suite: {split: check}
seed: 103
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-600, -300], [300, -300], [300, 400], [-300, 400], [300, 400], [300, 0]]
    speed_mps: 12
    pauses:
      - {at_waypoint: 2, duration_s: 30}
  carrier_offset: {offset_hz: 25}
uavs:
  - id: U1
    start_m: [-761, 1631]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061]]
    schedule:
      - {state: OLOS, until_s: 41}
      - {state: NLOS, until_s: 78}
      - {state: OLOS, until_s: 197}
      - {state: NLOS, until_s: 240}
      - {state: LOS, until_s: 300}
  - id: U2
    start_m: [1755, 1637]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782], [1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782]]
    schedule:
      - {state: LOS, until_s: 183}
      - {state: NLOS, until_s: 192}
      - {state: OLOS, until_s: 200}
      - {state: NLOS, until_s: 240}
      - {state: LOS, until_s: 248}
      - {state: NLOS, until_s: 260}
      - {state: OLOS, until_s: 273}
      - {state: NLOS, until_s: 300}
  - id: U3
    start_m: [2624, -1454]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391], [896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391]]
    schedule:
      - {state: LOS, until_s: 20}
      - {state: NLOS, until_s: 29}
      - {state: OLOS, until_s: 37}
      - {state: NLOS, until_s: 45}
      - {state: LOS, until_s: 199}
      - {state: NLOS, until_s: 240}
      - {state: LOS, until_s: 250}
      - {state: NLOS, until_s: 266}
      - {state: LOS, until_s: 293}
      - {state: NLOS, until_s: 300}
  - id: U4
    start_m: [-687, -3534]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-2331, -1888], [-2801, 1075], [-469, 2963], [2331, 1888], [2801, -1075], [469, -2963], [-2331, -1888], [-2801, 1075], [-469, 2963], [2331, 1888], [2801, -1075], [469, -2963]]
    schedule:
      - {state: LOS, until_s: 63}
      - {state: NLOS, until_s: 96}
      - {state: OLOS, until_s: 126}
      - {state: NLOS, until_s: 173}
      - {state: LOS, until_s: 200}
      - {state: NLOS, until_s: 240}
      - {state: LOS, until_s: 269}
      - {state: NLOS, until_s: 290}
      - {state: OLOS, until_s: 300}
  - id: U5
    start_m: [-2025, -249]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1426, 926], [89, 1698], [1515, 772], [1426, -926], [-89, -1698], [-1515, -772], [-1426, 926], [89, 1698], [1515, 772], [1426, -926], [-89, -1698], [-1515, -772]]
    schedule:
      - {state: LOS, until_s: 36}
      - {state: NLOS, until_s: 44}
      - {state: OLOS, until_s: 200}
      - {state: NLOS, until_s: 240}
      - {state: OLOS, until_s: 300}
propagation:
  model: schedule
measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 8.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: random_walk
    bias_walk_hz_per_sqrt_s: 1.0
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 18
    shadowing_sigma_db: 3.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  carrier_offset_sigma_hz: 100
