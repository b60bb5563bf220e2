# Check half. Signal mode (docs/signal.md): DFSs estimated from simulated 1 kHz complex baseband
# samples of a BPSK signal with a residual carrier; a vehicle in stop-and-go traffic (6 m/s, stops of
# 20-30 s), 5 UAVs at 1.2-2.5 km; about 30% NLOS, 18 dB below LOS; unknown carrier offset (30 Hz,
# prior std 100 Hz).
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c08-signal-5uav-stopgo
suite: {split: check}
seed: 108
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  route:
    waypoints_m: [[-300, 300], [300, 300], [300, -300], [-100, -300]]
    speed_mps: 6
    pauses:
      - {at_waypoint: 1, duration_s: 30}
      - {at_waypoint: 2, duration_s: 20}
  carrier_offset: {offset_hz: 30}
uavs:
  - id: U1
    start_m: [-609, 1305]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[311, 1159], [1159, 311], [849, -849], [-311, -1159], [-1159, -311], [-849, 849], [311, 1159], [1159, 311], [849, -849], [-311, -1159], [-1159, -311], [-849, 849], [311, 1159], [1159, 311], [849, -849], [-311, -1159], [-1159, -311], [-849, 849]]
  - id: U2
    start_m: [1580, 1473]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[1798, 94], [980, -1510], [-817, -1604], [-1798, -94], [-980, 1510], [817, 1604], [1798, 94], [980, -1510], [-817, -1604], [-1798, -94], [-980, 1510], [817, 1604]]
  - id: U3
    start_m: [2624, -1454]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391], [896, -2334], [-1573, -1943], [-2469, 391], [-896, 2334], [1573, 1943], [2469, -391]]
  - id: U4
    start_m: [-275, -1414]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-933, -755], [-1120, 430], [-188, 1185], [933, 755], [1120, -430], [188, -1185], [-933, -755], [-1120, 430], [-188, 1185], [933, 755], [1120, -430], [188, -1185], [-933, -755], [-1120, 430], [-188, 1185], [933, 755], [1120, -430], [188, -1185]]
  - id: U5
    start_m: [-2144, -263]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-1510, 980], [94, 1798], [1604, 817], [1510, -980], [-94, -1798], [-1604, -817], [-1510, 980], [94, 1798], [1604, 817], [1510, -980], [-94, -1798], [-1604, -817]]
propagation:
  model: markov
  markov: {mean_los_s: 70, mean_nlos_s: 30, olos_share: 0.25, start_state: LOS}

measurement:
  model: signal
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
    nlos_excess_loss_db: 18
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05
  signal:
    waveform: bpsk

estimation:
  carrier_offset_sigma_hz: 100
