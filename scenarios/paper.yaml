# Cooperative SDF in the spirit of Kelner, "Cooperative System of Emission Source
# Localization Based on SDF": five UAVs launched together fan out over a city,
# a vehicle-borne emitter drives on streets, and the propagation to each UAV
# switches between LOS/OLOS and NLOS on a per-UAV schedule (the paper's Fig. 3).
# Every field is documented in docs/scenario.md.
name: paper
seed: 2026
runs: 20
carrier_hz: 900.0e+6
duration_s: 360

emitter:
  altitude_m: 1.5
  route:
    waypoints_m: [[1500, 2200], [1500, 2900], [2100, 2900], [2100, 3400], [2700, 3400]]
    speed_mps: 8.0
    pauses:
      - {at_waypoint: 2, duration_s: 30}

uavs:
  - id: U1
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 25
    legs: [{heading_deg: 20, duration_s: 150}, {heading_deg: 110, duration_s: 110}, {heading_deg: 200, duration_s: 100}]
    schedule:
      - {state: NLOS, until_s: 40}
      - {state: LOS, until_s: 150}
      - {state: OLOS, until_s: 200}
      - {state: LOS, until_s: 300}
      - {state: NLOS, until_s: 330}
      - {state: LOS, until_s: 360}
  - id: U2
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 25
    legs: [{heading_deg: 40, duration_s: 130}, {heading_deg: 130, duration_s: 120}, {heading_deg: 220, duration_s: 110}]
    schedule:
      - {state: NLOS, until_s: 60}
      - {state: LOS, until_s: 130}
      - {state: NLOS, until_s: 190}
      - {state: OLOS, until_s: 280}
      - {state: NLOS, until_s: 310}
      - {state: LOS, until_s: 360}
  - id: U3
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 25
    legs: [{heading_deg: 60, duration_s: 120}, {heading_deg: -30, duration_s: 130}, {heading_deg: -120, duration_s: 110}]
    schedule:
      - {state: NLOS, until_s: 120}
      - {state: OLOS, until_s: 160}
      - {state: NLOS, until_s: 260}
      - {state: LOS, until_s: 290}
      - {state: NLOS, until_s: 360}
  - id: U4
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 25
    legs: [{heading_deg: 80, duration_s: 110}, {heading_deg: -10, duration_s: 140}, {heading_deg: -100, duration_s: 110}]
    schedule:
      - {state: NLOS, until_s: 80}
      - {state: LOS, until_s: 140}
      - {state: NLOS, until_s: 200}
      - {state: LOS, until_s: 250}
      - {state: OLOS, until_s: 290}
      - {state: NLOS, until_s: 360}
  - id: U5
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 25
    legs: [{heading_deg: 0, duration_s: 140}, {heading_deg: 90, duration_s: 120}, {heading_deg: 180, duration_s: 100}]
    schedule:
      - {state: NLOS, until_s: 100}
      - {state: OLOS, until_s: 130}
      - {state: NLOS, until_s: 230}
      - {state: LOS, until_s: 270}
      - {state: NLOS, until_s: 360}

propagation:
  model: schedule

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 3.0
    bias_sigma_hz: 4.0
    bias_correlation_s: 30
    outlier_probability: 0.05
    outlier_sigma_hz: 20
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 25
    shadowing_sigma_db: 2
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  motion: cv
  accel_sigma: 0.5
