name: sweep-uav-count
runs: 10
methods: all
parameters:
  - path: uavs.count
    values: [1, 2, 3, 4, 5, 6, 7, 8]
    label: number of UAVs
scenario:
  name: fleet
  seed: 2027
  carrier_hz: 900.0e+6
  duration_s: 240
  emitter:
    altitude_m: 1.5
    route:
      waypoints_m: [[600, -400], [600, -650], [850, -650]]
      speed_mps: 1.5
      pauses:
        - {at_waypoint: 0, duration_s: 40}
        - {at_waypoint: 1, duration_s: 40}
  uavs:
    count: 8
    start_m: [0, 0]
    altitude_m: 300
    speed_mps: 30
    first_heading_deg: 20
    sector_deg: 100
    turn_rate_deg_s: 6
    legs:
      - {turn_deg: 0, duration_s: 30}
      - {turn_deg: 60, duration_s: 35}
      - {turn_deg: 60, duration_s: 35}
      - {turn_deg: 60, duration_s: 35}
      - {turn_deg: 60, duration_s: 35}
      - {turn_deg: 60, duration_s: 35}
      - {turn_deg: 60, duration_s: 35}
  propagation:
    model: markov
    markov: {mean_los_s: 60, mean_nlos_s: 40, olos_share: 0.3, start_state: NLOS}
