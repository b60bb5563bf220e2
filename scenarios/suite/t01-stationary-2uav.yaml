# Tune half. A stationary emitter seen by 2 UAVs circling close (0.4-1.2 km slant range), on a
# known carrier; a clean channel: LOS sigma 0.2 Hz, about 10% NLOS in short stretches, each with
# a bias constant over the stretch, 25 dB below LOS. The trackers assume a moving emitter (cv).
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t01-stationary-2uav
suite: {split: tune}
seed: 1
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  position_m: [0, 0]
uavs:
  - id: U1
    start_m: [-254, 544]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[129, 483], [483, 129], [354, -354], [-129, -483], [-483, -129], [-354, 354], [129, 483], [483, 129], [354, -354], [-129, -483], [-483, -129], [-354, 354], [129, 483], [483, 129], [354, -354], [-129, -483], [-483, -129], [-354, 354], [129, 483], [483, 129], [354, -354], [-129, -483], [-483, -129], [-354, 354]]
  - id: U2
    start_m: [507, -1088]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707], [-259, -966], [-966, -259], [-707, 707], [259, 966], [966, 259], [707, -707]]
propagation:
  model: markov
  markov: {mean_los_s: 135, mean_nlos_s: 15, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.2}
  olos: {sigma_hz: 0.5}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 8.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: constant
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 25
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  motion: cv
