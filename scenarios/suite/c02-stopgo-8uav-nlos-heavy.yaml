# Check half. Stop-and-go (4 m/s, stops of 30-50 s) tracked by 8 UAVs at 1.5-3.5 km; about 60%
# of the rows NLOS, including one 60 s spell (120-180 s) in which every UAV is NLOS; biases
# constant per stretch (10 Hz), only 10 dB below LOS; known carrier.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c02-stopgo-8uav-nlos-heavy
suite: {split: check}
seed: 102
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[200, -300], [200, 150], [-250, 150], [-250, 450]]
    speed_mps: 4
    pauses:
      - {at_waypoint: 0, duration_s: 30}
      - {at_waypoint: 1, duration_s: 50}
      - {at_waypoint: 2, duration_s: 40}
uavs:
  - id: U1
    start_m: [-761, 1631]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061], [388, 1449], [1449, 388], [1061, -1061], [-388, -1449], [-1449, -388], [-1061, 1061]]
    schedule:
      - {state: NLOS, until_s: 63}
      - {state: LOS, until_s: 86}
      - {state: NLOS, until_s: 115}
      - {state: LOS, until_s: 120}
      - {state: NLOS, until_s: 180}
      - {state: OLOS, until_s: 278}
      - {state: NLOS, until_s: 287}
      - {state: LOS, until_s: 300}
  - id: U2
    start_m: [821, 2255]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1732, 1000], [1732, -1000], [0, -2000], [-1732, -1000], [-1732, 1000], [0, 2000], [1732, 1000], [1732, -1000], [0, -2000], [-1732, -1000], [-1732, 1000], [0, 2000]]
    schedule:
      - {state: LOS, until_s: 8}
      - {state: NLOS, until_s: 77}
      - {state: OLOS, until_s: 120}
      - {state: NLOS, until_s: 181}
      - {state: LOS, until_s: 189}
      - {state: NLOS, until_s: 220}
      - {state: OLOS, until_s: 228}
      - {state: NLOS, until_s: 292}
      - {state: LOS, until_s: 300}
  - id: U3
    start_m: [2719, 1268]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[2415, -647], [647, -2415], [-1768, -1768], [-2415, 647], [-647, 2415], [1768, 1768], [2415, -647], [647, -2415], [-1768, -1768], [-2415, 647], [-647, 2415], [1768, 1768]]
    schedule:
      - {state: LOS, until_s: 28}
      - {state: NLOS, until_s: 36}
      - {state: LOS, until_s: 71}
      - {state: NLOS, until_s: 99}
      - {state: LOS, until_s: 108}
      - {state: NLOS, until_s: 208}
      - {state: LOS, until_s: 300}
  - id: U4
    start_m: [3383, -1231]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1500, -2598], [-1500, -2598], [-3000, 0], [-1500, 2598], [1500, 2598], [3000, 0], [1500, -2598], [-1500, -2598], [-3000, 0], [-1500, 2598], [1500, 2598], [3000, 0]]
    schedule:
      - {state: LOS, until_s: 27}
      - {state: NLOS, until_s: 71}
      - {state: LOS, until_s: 103}
      - {state: NLOS, until_s: 180}
      - {state: LOS, until_s: 268}
      - {state: NLOS, until_s: 298}
      - {state: LOS, until_s: 300}
  - id: U5
    start_m: [1775, -3806]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-906, -3381], [-3381, -906], [-2475, 2475], [906, 3381], [3381, 906], [2475, -2475], [-906, -3381], [-3381, -906], [-2475, 2475], [906, 3381], [3381, 906], [2475, -2475]]
    schedule:
      - {state: NLOS, until_s: 8}
      - {state: OLOS, until_s: 41}
      - {state: NLOS, until_s: 52}
      - {state: LOS, until_s: 81}
      - {state: NLOS, until_s: 93}
      - {state: OLOS, until_s: 120}
      - {state: NLOS, until_s: 180}
      - {state: LOS, until_s: 198}
      - {state: NLOS, until_s: 234}
      - {state: LOS, until_s: 251}
      - {state: NLOS, until_s: 269}
      - {state: LOS, until_s: 277}
      - {state: NLOS, until_s: 293}
      - {state: LOS, until_s: 300}
  - id: U6
    start_m: [-616, -1691]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1299, -750], [-1299, 750], [0, 1500], [1299, 750], [1299, -750], [0, -1500], [-1299, -750], [-1299, 750], [0, 1500], [1299, 750], [1299, -750], [0, -1500]]
    schedule:
      - {state: NLOS, until_s: 8}
      - {state: OLOS, until_s: 57}
      - {state: NLOS, until_s: 93}
      - {state: LOS, until_s: 101}
      - {state: NLOS, until_s: 116}
      - {state: OLOS, until_s: 120}
      - {state: NLOS, until_s: 300}
  - id: U7
    start_m: [-2175, -1014]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1932, 518], [-518, 1932], [1414, 1414], [1932, -518], [518, -1932], [-1414, -1414], [-1932, 518], [-518, 1932], [1414, 1414], [1932, -518], [518, -1932], [-1414, -1414]]
    schedule:
      - {state: LOS, until_s: 45}
      - {state: NLOS, until_s: 96}
      - {state: LOS, until_s: 107}
      - {state: NLOS, until_s: 200}
      - {state: OLOS, until_s: 217}
      - {state: NLOS, until_s: 225}
      - {state: LOS, until_s: 251}
      - {state: NLOS, until_s: 269}
      - {state: LOS, until_s: 277}
      - {state: NLOS, until_s: 300}
  - id: U8
    start_m: [-2819, 1026]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1250, 2165], [1250, 2165], [2500, 0], [1250, -2165], [-1250, -2165], [-2500, 0], [-1250, 2165], [1250, 2165], [2500, 0], [1250, -2165], [-1250, -2165], [-2500, 0]]
    schedule:
      - {state: LOS, until_s: 41}
      - {state: NLOS, until_s: 49}
      - {state: OLOS, until_s: 60}
      - {state: NLOS, until_s: 103}
      - {state: LOS, until_s: 120}
      - {state: NLOS, until_s: 180}
      - {state: LOS, until_s: 211}
      - {state: NLOS, until_s: 223}
      - {state: LOS, until_s: 234}
      - {state: NLOS, until_s: 299}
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
    bias_sigma_hz: 10.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    bias_kind: constant
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 10
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
