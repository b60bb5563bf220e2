# Tune half. A vehicle in stop-and-go traffic (5 m/s, stops of 20-40 s) tracked by 5 UAVs at
# 1.5-3 km; about 35% of the rows NLOS, including one 40 s spell (150-190 s) in which every UAV is
# NLOS; NLOS biases walk (random walk 1 Hz/sqrt(s)) from a 6 Hz start; NLOS 16 dB below LOS. The
# carrier offset (40 Hz) is unknown to the trackers.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: t02-stopgo-5uav-spell
suite: {split: tune}
seed: 2
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-300, -200], [-300, 200], [200, 200], [200, 500]]
    speed_mps: 5
    pauses:
      - {at_waypoint: 0, duration_s: 30}
      - {at_waypoint: 1, duration_s: 40}
      - {at_waypoint: 2, duration_s: 20}
  carrier_offset: {offset_hz: 40}
uavs:
  - id: U1
    start_m: [-761, 1631]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061]]
    schedule:
      - {state: NLOS, until_s: 8}
      - {state: OLOS, until_s: 48}
      - {state: NLOS, until_s: 84}
      - {state: OLOS, until_s: 150}
      - {state: NLOS, until_s: 195}
      - {state: LOS, until_s: 234}
      - {state: NLOS, until_s: 289}
      - {state: LOS, until_s: 300}
  - id: U2
    start_m: [1755, 1637]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782], [1997, 105], [1089, -1677], [-908, -1782], [-1997, -105], [-1089, 1677], [908, 1782]]
    schedule:
      - {state: LOS, until_s: 34}
      - {state: NLOS, until_s: 84}
      - {state: LOS, until_s: 150}
      - {state: NLOS, until_s: 190}
      - {state: LOS, until_s: 300}
  - id: U3
    start_m: [2624, -1454]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391], [896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391]]
    schedule:
      - {state: NLOS, until_s: 8}
      - {state: LOS, until_s: 56}
      - {state: NLOS, until_s: 102}
      - {state: LOS, until_s: 150}
      - {state: NLOS, until_s: 192}
      - {state: OLOS, until_s: 281}
      - {state: NLOS, until_s: 296}
      - {state: LOS, until_s: 300}
  - id: U4
    start_m: [-687, -3534]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-2331, -1888], [-2801, 1075], [-469, 2963], [2331, 1888], [2801, -1075], [469, -2963], [-2331, -1888], [-2801, 1075], [-469, 2963], [2331, 1888], [2801, -1075], [469, -2963]]
    schedule:
      - {state: LOS, until_s: 66}
      - {state: NLOS, until_s: 88}
      - {state: LOS, until_s: 117}
      - {state: NLOS, until_s: 223}
      - {state: LOS, until_s: 297}
      - {state: NLOS, until_s: 300}
  - id: U5
    start_m: [-2144, -263]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1510, 980], [94, 1798], [1604, 817], [1510, -980], [-94, -1798], [-1604, -817], [-1510, 980], [94, 1798], [1604, 817], [1510, -980], [-94, -1798], [-1604, -817]]
    schedule:
      - {state: LOS, until_s: 150}
      - {state: NLOS, until_s: 190}
      - {state: OLOS, until_s: 253}
      - {state: NLOS, until_s: 261}
      - {state: LOS, until_s: 269}
      - {state: NLOS, until_s: 291}
      - {state: LOS, until_s: 300}
propagation:
  model: schedule
measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 6.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: random_walk
    bias_walk_hz_per_sqrt_s: 1.0
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 16
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  carrier_offset_sigma_hz: 100
