# Tune half. A city with building geometry (10 x 10 blocks of 2 x 2 buildings, 10-40 m tall,
# 18 m streets, as scenarios/city.yaml on a smaller grid): a vehicle drives the streets at 6 m/s,
# stopping 8 s at every junction; 4 UAVs loop 600-900 m hexagons round the centre at 400 m; the
# LOS/OLOS/NLOS state of each ray follows from the buildings (docs/city.md). Known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t06-city-4uav
suite: {split: tune}
seed: 6
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
city:
  grid:
    origin_m: [0, 0]
    blocks_x: 10
    blocks_y: 10
    block_size_m: 100
    street_width_m: 18
    height_mean_m: 22
    height_sigma_m: 7
    buildings_per_block: 4
    setback_m: 2
    seed: 21
  fresnel_fraction_olos: 0.6
  roof_margin_m: 2
  route:
    start_m: [200, 250]
    end_m: [950, 900]
    speed_mps: 6
    stop_at_junctions_s: 8
propagation:
  model: city

emitter:
  altitude_m: 1.5
uavs:
  - id: U1
    start_m: [286, 1243]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014]]
  - id: U2
    start_m: [1569, 1046]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[1459, 357], [823, -279], [-46, -46], [-279, 823], [357, 1459], [1226, 1226], [1459, 357], [823, -279], [-46, -46], [-279, 823], [357, 1459], [1226, 1226], [1459, 357], [823, -279], [-46, -46], [-279, 823], [357, 1459], [1226, 1226]]
  - id: U3
    start_m: [894, -63]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166], [435, 10], [10, 435], [166, 1014], [745, 1170], [1170, 745], [1014, 166]]
  - id: U4
    start_m: [-389, 134]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[-279, 823], [357, 1459], [1226, 1226], [1459, 357], [823, -279], [-46, -46], [-279, 823], [357, 1459], [1226, 1226], [1459, 357], [823, -279], [-46, -46], [-279, 823], [357, 1459], [1226, 1226], [1459, 357], [823, -279], [-46, -46]]
measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 10.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_correlation_s: 60
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 25
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
