# The founding paper's tactical scenario for a hypothetical city (Kelner, "Cooperative
# System of Emission Source Localization Based on SDF", Fig. 2): a fleet of UAVs is
# launched from one point outside the city, each on its own initial search direction,
# to locate a vehicle-borne emitter driving through the streets on a known 900 MHz
# carrier. The LOS / OLOS / NLOS state of every emitter-UAV ray follows from the
# buildings (propagation model `city`, rule in docs/city.md) instead of a schedule.
# `guidance` is off: the UAVs fly their search loops (the paper's open loop); set
# `guidance.enabled: true` to steer them from the fused estimate (closed loop;
# comparison: docs/scripts/city_open_vs_closed.py). Fields: docs/scenario.md.
name: city
seed: 2026
runs: 20
carrier_hz: 900.0e+6
duration_s: 600

# 20 x 20 blocks of 2 x 2 buildings (1600 buildings, 10-40 m tall) on a 2.36 km square,
# 18 m streets; the vehicle drives from the south-west quarter to the north-east one,
# stopping 8 s at every junction it crosses (traffic lights).
city:
  grid:
    origin_m: [0, 0]
    blocks_x: 20
    blocks_y: 20
    block_size_m: 100
    street_width_m: 18
    height_mean_m: 22
    height_sigma_m: 7
    buildings_per_block: 4
    setback_m: 2
    seed: 11
  fresnel_fraction_olos: 0.6
  roof_margin_m: 2
  route:
    start_m: [800, 700]
    end_m: [1650, 1700]
    speed_mps: 6
    stop_at_junctions_s: 10

emitter:
  altitude_m: 1.5

# Launched together from one point south-west of the city (the paper's blue dot), each UAV
# flies out on its own search direction (21, 32, 45, 58, 69 deg) to its own search area and
# loops a hexagon of 600 m radius round it, clockwise (one loop per 2 min).
uavs:
  - id: U1
    start_m: [-300, -300]
    altitude_m: 400
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183], [235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183], [235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183], [235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183], [235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183], [235, 1090], [-143, 1557], [73, 2117], [665, 2210], [1043, 1743], [827, 1183]]
  - id: U2
    start_m: [-300, -300]
    altitude_m: 400
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320], [731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320], [731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320], [731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320], [731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320], [731, 1342], [450, 1872], [769, 2380], [1369, 2358], [1650, 1828], [1331, 1320]]
  - id: U3
    start_m: [-300, -300]
    altitude_m: 400
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620], [776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620], [776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620], [776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620], [776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620], [776, 776], [620, 1355], [1045, 1780], [1624, 1624], [1780, 1045], [1355, 620]]
  - id: U4
    start_m: [-300, -300]
    altitude_m: 400
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450], [1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450], [1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450], [1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450], [1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450], [1342, 731], [1320, 1331], [1828, 1650], [2358, 1369], [2380, 769], [1872, 450]]
  - id: U5
    start_m: [-300, -300]
    altitude_m: 400
    speed_mps: 30
    turn_rate_deg_s: 6
    waypoints_m: [[1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143], [1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143], [1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143], [1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143], [1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143], [1090, 235], [1183, 827], [1743, 1043], [2210, 665], [2117, 73], [1557, -143]]

propagation:
  model: city

measurement:
  model: error
  interval_s: 1.0
  los: {sigma_hz: 0.3}
  olos: {sigma_hz: 0.8}
  nlos:
    sigma_hz: 4.0
    bias_sigma_hz: 10.0
    bias_correlation_s: 60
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
  windowed:
    window: 20
    max_position_std_m: 1000

# Closed-loop guidance (off: the paper's open loop). When on, once the fused estimate's
# worst-direction std is below 300 m, each UAV orbits it clockwise outside a stand-off of
# 300 m + 0.5 sigma, flying abeam of it, the UAVs spreading their bearings round it.
guidance:
  enabled: false
  steering_method: auto
  start_s: 60
  engage_position_std_m: 300
  update_interval_s: 1
  standoff_m: 300
  standoff_sigma_gain: 0.5
  orbit_factor: 1.25
  spread_gain: 0.3
  orbit_direction: clockwise
