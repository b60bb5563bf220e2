# Check half. A far field: a stationary emitter 55 km away, 5 UAVs at 120 m/s and 1.2 km altitude
# flying box patterns 6 km apart, a 1.2 GHz carrier with an unknown offset (-500 Hz, prior std
# 1 kHz); the trackers know the emitter is stationary. Mostly LOS (10% NLOS, 25 dB down).
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c07-farfield-5uav
suite: {split: check}
seed: 107
runs: 10
carrier_hz: 1.2e+9
duration_s: 300
emitter:
  position_m: [-25000, 45000]
  carrier_offset: {offset_hz: -500}
uavs:
  - id: U1
    start_m: [0, 0]
    altitude_m: 1200
    speed_mps: 120
    legs:
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
  - id: U2
    start_m: [6000, 0]
    altitude_m: 1200
    speed_mps: 120
    legs:
      - {heading_deg: 90, duration_s: 60}
      - {heading_deg: 180, duration_s: 30}
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
      - {heading_deg: 90, duration_s: 60}
      - {heading_deg: 180, duration_s: 30}
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
      - {heading_deg: 90, duration_s: 60}
      - {heading_deg: 180, duration_s: 30}
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
  - id: U3
    start_m: [0, 6000]
    altitude_m: 1200
    speed_mps: 120
    legs:
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 360, duration_s: 60}
      - {heading_deg: 450, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 360, duration_s: 60}
      - {heading_deg: 450, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 360, duration_s: 60}
      - {heading_deg: 450, duration_s: 30}
  - id: U4
    start_m: [6000, 6000]
    altitude_m: 1200
    speed_mps: 120
    legs:
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
      - {heading_deg: 450, duration_s: 60}
      - {heading_deg: 540, duration_s: 30}
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
      - {heading_deg: 450, duration_s: 60}
      - {heading_deg: 540, duration_s: 30}
      - {heading_deg: 270, duration_s: 60}
      - {heading_deg: 360, duration_s: 30}
      - {heading_deg: 450, duration_s: 60}
      - {heading_deg: 540, duration_s: 30}
  - id: U5
    start_m: [0, 12000]
    altitude_m: 1200
    speed_mps: 120
    legs:
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
      - {heading_deg: 0, duration_s: 60}
      - {heading_deg: 90, duration_s: 30}
      - {heading_deg: 180, duration_s: 60}
      - {heading_deg: 270, duration_s: 30}
propagation:
  model: markov
  markov: {mean_los_s: 180, mean_nlos_s: 20, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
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
    nlos_excess_loss_db: 25
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  motion: stationary
  carrier_offset_sigma_hz: 1000
  windowed:
    max_range_m: 100000
