# Check half. A stationary emitter, 2 UAVs at 0.3-1.5 km slant range, an unknown carrier offset
# (-60 Hz, prior std 100 Hz), LOS sigma 0.5 Hz; about 15% NLOS with multipath spread (12 paths,
# 30 deg) and a Gauss-Markov bias, 22 dB below LOS. The trackers know the emitter is stationary.
# Regime table and rule: docs/suite.md. Fields: docs/scenario.md.
name: c01-stationary-2uav-unknown-carrier
suite: {split: check}
seed: 101
runs: 10
carrier_hz: 900.0e+6
duration_s: 300
emitter:
  position_m: [200, -100]
  carrier_offset: {offset_hz: -60}
uavs:
  - id: U1
    start_m: [-203, 435]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[104, 386], [386, 104], [283, -283], [-104, -386], [-386, -104], [-283, 283], [104, 386], [386, 104], [283, -283], [-104, -386], [-386, -104], [-283, 283], [104, 386], [386, 104], [283, -283], [-104, -386], [-386, -104], [-283, 283], [104, 386], [386, 104], [283, -283], [-104, -386], [-386, -104], [-283, 283], [104, 386], [386, 104], [283, -283], [-104, -386], [-386, -104], [-283, 283]]
  - id: U2
    start_m: [609, -1305]
    altitude_m: 300
    speed_mps: 30
    waypoints_m: [[-311, -1159], [-1159, -311], [-849, 849], [311, 1159], [1159, 311], [849, -849], [-311, -1159], [-1159, -311], [-849, 849], [311, 1159], [1159, 311], [849, -849], [-311, -1159], [-1159, -311], [-849, 849], [311, 1159], [1159, 311], [849, -849]]
propagation:
  model: markov
  markov: {mean_los_s: 48, mean_nlos_s: 12, olos_share: 0.25, start_state: LOS}

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.5}
  olos: {sigma_hz: 1.0}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 4.0
    outlier_probability: 0.05
    outlier_sigma_hz: 20
    multipath: {paths: 12, azimuth_spread_deg: 30}
  power:
    transmit_power_dbm: 37
    olos_excess_loss_db: 6
    nlos_excess_loss_db: 22
    shadowing_sigma_db: 2.0
    noise_floor_dbm: -130
  navigation:
    position_sigma_m: 2.0
    velocity_sigma_mps: 0.05

estimation:
  motion: stationary
  carrier_offset_sigma_hz: 100
