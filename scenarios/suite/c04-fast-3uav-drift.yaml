# Check half. An emitter at 25 m/s on a 2.4 x 1 km ring road, 3 UAVs circling at 3-4 km; a good
# receiver (LOS sigma 0.2 Hz), about 10% NLOS with biases constant per stretch, 25 dB below LOS;
# a drifting carrier offset (-15 Hz, 0.08 Hz/s, random walk 0.05 Hz/sqrt(s)), unknown.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c04-fast-3uav-drift
suite: {split: check}
seed: 104
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-1200, -500], [1200, -500], [1200, 500], [-1200, 500]]
    speed_mps: 25
    loop: true
  carrier_offset: {offset_hz: -15, drift_hz_per_s: 0.08, random_walk_hz_per_sqrt_s: 0.05}
uavs:
  - id: U1
    start_m: [-1521, 3263]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[776, 2898], [2898, 776], [2121, -2121], [-776, -2898], [-2898, -776], [-2121, 2121], [776, 2898], [2898, 776], [2121, -2121], [-776, -2898], [-2898, -776], [-2121, 2121]]
  - id: U2
    start_m: [4184, -366]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[2475, -2475], [-906, -3381], [-3381, -906], [-2475, 2475], [906, 3381], [3381, 906], [2475, -2475], [-906, -3381], [-3381, -906], [-2475, 2475], [906, 3381], [3381, 906]]
  - id: U3
    start_m: [-2753, -3932]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-3864, -1035], [-2828, 2828], [1035, 3864], [3864, 1035], [2828, -2828], [-1035, -3864], [-3864, -1035], [-2828, 2828], [1035, 3864], [3864, 1035], [2828, -2828], [-1035, -3864]]
propagation:
  model: markov
  markov: {mean_los_s: 135, mean_nlos_s: 15, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.2}
  olos: {sigma_hz: 0.6}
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
  carrier_offset_sigma_hz: 50
