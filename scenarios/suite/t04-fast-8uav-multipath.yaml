# Tune half. An emitter at 25 m/s on a 2 x 1.2 km ring road (corners every 50-80 s), 8 UAVs
# circling at 3-4.5 km (1.5-5 km slant range); about 20% NLOS whose DFS is the power-weighted mean
# of 8 paths spread 20 deg in azimuth about the direct bearing, plus a Gauss-Markov bias; 18 dB
# below LOS; a poor receiver: LOS sigma 1 Hz. Known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t04-fast-8uav-multipath
suite: {split: tune}
seed: 4
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-1000, -600], [1000, -600], [1000, 600], [-1000, 600]]
    speed_mps: 25
    loop: true
uavs:
  - id: U1
    start_m: [-1521, 3263]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[776, 2898], [2898, 776], [2121, -2121], [-776, -2898], [-2898, -776], [-2121, 2121], [776, 2898], [2898, 776], [2121, -2121], [-776, -2898], [-2898, -776], [-2121, 2121]]
  - id: U2
    start_m: [1436, 3947]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[3031, 1750], [3031, -1750], [0, -3500], [-3031, -1750], [-3031, 1750], [0, 3500], [3031, 1750], [3031, -1750], [0, -3500], [-3031, -1750], [-3031, 1750], [0, 3500]]
  - id: U3
    start_m: [4350, 2029]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[3864, -1035], [1035, -3864], [-2828, -2828], [-3864, 1035], [-1035, 3864], [2828, 2828], [3864, -1035], [1035, -3864], [-2828, -2828], [-3864, 1035], [-1035, 3864], [2828, 2828]]
  - id: U4
    start_m: [5074, -1847]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[2250, -3897], [-2250, -3897], [-4500, 0], [-2250, 3897], [2250, 3897], [4500, 0], [2250, -3897], [-2250, -3897], [-4500, 0], [-2250, 3897], [2250, 3897], [4500, 0]]
  - id: U5
    start_m: [1521, -3263]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-776, -2898], [-2898, -776], [-2121, 2121], [776, 2898], [2898, 776], [2121, -2121], [-776, -2898], [-2898, -776], [-2121, 2121], [776, 2898], [2898, 776], [2121, -2121]]
  - id: U6
    start_m: [-1436, -3947]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-3031, -1750], [-3031, 1750], [0, 3500], [3031, 1750], [3031, -1750], [0, -3500], [-3031, -1750], [-3031, 1750], [0, 3500], [3031, 1750], [3031, -1750], [0, -3500]]
  - id: U7
    start_m: [-4350, -2029]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-3864, 1035], [-1035, 3864], [2828, 2828], [3864, -1035], [1035, -3864], [-2828, -2828], [-3864, 1035], [-1035, 3864], [2828, 2828], [3864, -1035], [1035, -3864], [-2828, -2828]]
  - id: U8
    start_m: [-5074, 1847]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-2250, 3897], [2250, 3897], [4500, 0], [2250, -3897], [-2250, -3897], [-4500, 0], [-2250, 3897], [2250, 3897], [4500, 0], [2250, -3897], [-2250, -3897], [-4500, 0]]
propagation:
  model: markov
  markov: {mean_los_s: 100, mean_nlos_s: 25, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 1.0}
  olos: {sigma_hz: 1.5}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 3.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_correlation_s: 30
    multipath: {paths: 8, azimuth_spread_deg: 20}
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 18
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
