# Check half. A vehicle at 15 m/s with corners and a U-turn, 4 UAVs at 1-2.5 km: U3 joins at 60 s,
# U4 at 150 s, U1 drops out from 80 to 140 s; about 25% NLOS with Gauss-Markov biases, 15 dB below
# LOS; a poor receiver (LOS sigma 1 Hz); known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c05-dropouts-4uav
suite: {split: check}
seed: 105
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-700, 0], [500, 0], [500, 600], [-100, 600], [500, 600], [500, -400]]
    speed_mps: 15
uavs:
  - id: U1
    start_m: [-507, 1088]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707]]
  - id: U2
    start_m: [1740, 811]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1545, -414], [414, -1545], [-1131, -1131], [-1545, 414], [-414, 1545], [1131, 1131], [1545, -414], [414, -1545], [-1131, -1131], [-1545, 414], [-414, 1545], [1131, 1131]]
  - id: U3
    start_m: [1116, -2393]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-569, -2125], [-2125, -569], [-1556, 1556], [569, 2125], [2125, 569], [1556, -1556], [-569, -2125], [-2125, -569], [-1556, 1556], [569, 2125], [2125, 569], [1556, -1556]]
  - id: U4
    start_m: [-2719, -1268]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-2415, 647], [-647, 2415], [1768, 1768], [2415, -647], [647, -2415], [-1768, -1768], [-2415, 647], [-647, 2415], [1768, 1768], [2415, -647], [647, -2415], [-1768, -1768]]
propagation:
  model: markov
  markov: {mean_los_s: 90, mean_nlos_s: 30, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 1.0}
  olos: {sigma_hz: 1.5}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 8.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_correlation_s: 40
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 15
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
  outages:
    - {uav: U3, until_s: 60}
    - {uav: U4, until_s: 150}
    - {uav: U1, from_s: 80, until_s: 140}
