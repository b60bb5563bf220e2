# Tune half. Signal mode (docs/signal.md): every DFS estimated from simulated 1 kHz complex
# baseband samples of an unmodulated carrier, Rician LOS, multi-elliptical NLOS scattering; a
# vehicle at 12 m/s round corners, 3 UAVs at 1-2 km; about 25% NLOS, 20 dB below LOS. Known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t08-signal-3uav
suite: {split: tune}
seed: 8
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-400, -300], [500, -300], [500, 400], [-200, 400]]
    speed_mps: 12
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
  markov: {mean_los_s: 75, mean_nlos_s: 25, olos_share: 0.25, start_state: LOS}

measurement:
  model: signal
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 8.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 20
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
