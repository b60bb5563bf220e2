# A small, fast sweep for the tests: 2 x 2 points of a 40 s, 2-3 UAV fleet, 3 runs each.
name: sweep-small
runs: 3
methods: [windowed, arithmetic, weighted]
parameters:
  - path: uavs.count
    values: [2, 3]
  - path: measurement.nlos.bias_sigma_hz
    values: [2.0, 8.0]
scenario:
  name: small-fleet
  seed: 11
  carrier_hz: 900.0e+6
  duration_s: 40
  emitter:
    altitude_m: 1.5
    route:
      waypoints_m: [[900, 600], [900, 800]]
      speed_mps: 2.0
  uavs:
    count: 3
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 30
    first_heading_deg: 20
    sector_deg: 90
    legs:
      - {turn_deg: 0, duration_s: 20}
      - {turn_deg: 60, duration_s: 20}
  propagation:
    model: markov
    markov: {mean_los_s: 20, mean_nlos_s: 15}
