# Tune half. A vehicle at 10 m/s with right-angle corners and a U-turn, 3 UAVs at 1-2 km; about
# 30% NLOS (random stretches), biases constant per stretch (10 Hz), 20 dB below LOS; LOS sigma
# 0.5 Hz; the carrier offset drifts (20 Hz, 0.05 Hz/s, random walk 0.05 Hz/sqrt(s)) and is unknown.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t03-corners-uturn-3uav
suite: {split: tune}
seed: 3
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-500, -400], [400, -400], [400, 300], [-300, 300], [400, 300], [400, -100]]
    speed_mps: 10
  carrier_offset: {offset_hz: 20, drift_hz_per_s: 0.05, random_walk_hz_per_sqrt_s: 0.05}
uavs:
  - id: U1
    start_m: [-507, 1088]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707]]
  - id: U2
    start_m: [1793, -157]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388]]
  - id: U3
    start_m: [-1377, -1966]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1932, -518], [-1414, 1414], [518, 1932], [1932, 518], [1414, -1414], [-518, -1932], [-1932, -518], [-1414, 1414], [518, 1932], [1932, 518], [1414, -1414], [-518, -1932]]
propagation:
  model: markov
  markov: {mean_los_s: 70, mean_nlos_s: 30, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.5}
  olos: {sigma_hz: 1.0}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 10.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: constant
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 20
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  carrier_offset_sigma_hz: 50
