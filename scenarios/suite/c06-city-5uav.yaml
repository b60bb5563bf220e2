# Check half. A city with building geometry (12 x 12 blocks of 2 x 2 buildings, 10-40 m tall, 18 m
# streets; other heights than the tune city): a vehicle drives the streets at 8 m/s, stopping 10 s
# at every junction; 5 UAVs loop 600-1000 m hexagons round the centre at 400 m; propagation from the
# buildings (docs/city.md). Known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c06-city-5uav
suite: {split: check}
seed: 106
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
city:
  grid:
    origin_m: [0, 0]
    blocks_x: 12
    blocks_y: 12
    block_size_m: 100
    street_width_m: 18
    height_mean_m: 22
    height_sigma_m: 7
    buildings_per_block: 4
    setback_m: 2
    seed: 31
  fresnel_fraction_olos: 0.6
  roof_margin_m: 2
  route:
    start_m: [250, 1100]
    end_m: [1100, 250]
    speed_mps: 8
    stop_at_junctions_s: 10
propagation:
  model: city

emitter:
  altitude_m: 1.5
uavs:
  - id: U1
    start_m: [404, 1361]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[863, 1288], [1288, 863], [1132, 284], [553, 128], [128, 553], [284, 1132], [863, 1288], [1288, 863], [1132, 284], [553, 128], [128, 553], [284, 1132], [863, 1288], [1288, 863], [1132, 284], [553, 128], [128, 553], [284, 1132], [863, 1288], [1288, 863], [1132, 284], [553, 128], [128, 553], [284, 1132]]
  - id: U2
    start_m: [1410, 1363]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[1507, 750], [1144, 37], [345, -5], [-91, 666], [272, 1379], [1071, 1421], [1507, 750], [1144, 37], [345, -5], [-91, 666], [272, 1379], [1071, 1421], [1507, 750], [1144, 37], [345, -5], [-91, 666], [272, 1379], [1071, 1421]]
  - id: U3
    start_m: [1758, 126]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[1066, -226], [79, -69], [-280, 864], [350, 1642], [1337, 1485], [1696, 552], [1066, -226], [79, -69], [-280, 864], [350, 1642], [1337, 1485], [1696, 552], [1066, -226], [79, -69], [-280, 864], [350, 1642], [1337, 1485], [1696, 552]]
  - id: U4
    start_m: [571, 1]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[242, 330], [148, 923], [614, 1301], [1174, 1086], [1268, 493], [802, 115], [242, 330], [148, 923], [614, 1301], [1174, 1086], [1268, 493], [802, 115], [242, 330], [148, 923], [614, 1301], [1174, 1086], [1268, 493], [802, 115], [242, 330], [148, 923], [614, 1301], [1174, 1086], [1268, 493], [802, 115]]
  - id: U5
    start_m: [-245, 591]
    altitude_m: 400
    speed_mps: 30
    waypoints_m: [[37, 1144], [750, 1507], [1421, 1071], [1379, 272], [666, -91], [-5, 345], [37, 1144], [750, 1507], [1421, 1071], [1379, 272], [666, -91], [-5, 345], [37, 1144], [750, 1507], [1421, 1071], [1379, 272], [666, -91], [-5, 345]]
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
