# Tune half. A vehicle at 8 m/s round corners, 5 UAVs at 1.5-2.5 km of which U4 joins 90 s late,
# U2 drops out from 100 to 160 s and U5 from 200 to 230 s; about 40% NLOS with random-walk biases,
# only 12 dB below LOS; LOS sigma 0.4 Hz; known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t05-dropouts-5uav
suite: {split: tune}
seed: 5
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-400, -400], [400, -400], [400, 400], [-400, 400], [-400, -200]]
    speed_mps: 8
uavs:
  - id: U1
    start_m: [-761, 1631]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061]]
  - id: U2
    start_m: [1755, 1637]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782], [1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782]]
  - id: U3
    start_m: [2624, -1454]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391], [896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391]]
  - id: U4
    start_m: [-343, -1767]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1166, -944], [-1400, 538], [-235, 1482], [1166, 944], [1400, -538], [235, -1482], [-1166, -944], [-1400, 538], [-235, 1482], [1166, 944], [1400, -538], [235, -1482]]
  - id: U5
    start_m: [-2382, -292]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1677, 1089], [105, 1997], [1782, 908], [1677, -1089], [-105, -1997], [-1782, -908], [-1677, 1089], [105, 1997], [1782, 908], [1677, -1089], [-105, -1997], [-1782, -908]]
propagation:
  model: markov
  markov: {mean_los_s: 45, mean_nlos_s: 30, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.4}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 6.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: random_walk
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 12
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
  outages:
    - {uav: U4, until_s: 90}
    - {uav: U2, from_s: 100, until_s: 160}
    - {uav: U5, from_s: 200, until_s: 230}
