# Scenario 7 (ours, issue 15): seven quadrotors in a pentagonal bipyramid that fly on after losing vehicles
# (safety.on_vehicle_loss: continue). Same airframe, position noise and safety timing as scenario 1; a
# different formation, graph, obstacles and waypoints.
# - formation: a pentagonal bipyramid. The leader 0 and vehicle 6 are its two apexes, h = 1.55 m either side
#   of the pentagon's plane, h = 2.25 m; followers 1-5 the pentagon, circumradius rho = 3.9 m. Pair distances:
#   apex to pentagon sqrt(rho^2 + h^2) = sqrt(15.21 + 5.0625) = 4.5025 m, apex to apex 2h = 4.5 m, pentagon
#   side 2 rho sin 36 deg = 4.585 m, pentagon diagonal 2 rho sin 72 deg = 7.418 m (not an edge).
#   Why this shape: BOTH apexes hold every other vehicle within 4.5025 m, so when the leader is lost its
#   successor (vehicle 6, formation.successors) leads the same shape with no reshaping inside the same
#   r_c; and losing a pentagon vertex leaves both apexes in place.
#   Its size comes from the take-off: the vehicles stand on the ground under their hover positions and
#   climb vertically, and the ground station holds when an estimated pair distance is below
#   safety.min_pair_distance_m (default d_low = 1.6 m), an estimate being up to u = 0.679 m short: so
#   every two vehicles must stand >= d_low + u = 2.279 m apart in (x, y). The bipyramid's axis is tilted
#   59 deg from the horizontal (about y) and the pentagon turned 16 deg about the axis (about x), which
#   spreads the ground positions most: the closest two (0 and 6) stand 2.318 m apart. A 3.1 m bipyramid
#   (rho 2.7, h 1.55) would fit r_c = 4.7 but its best ground spacing is 1.597 m: its first flight held
#   at take-off on "pair distance 1-7 = 1.56 m < min_pair_distance_m 1.6".
# - graph: the bipyramid's surface (10 apex-pentagon edges + the 5 pentagon sides = 15 = 3n - 6: minimally
#   rigid, a triangulated convex polyhedron) PLUS the apex-apex edge (6, 0): 16 edges, one redundant. Without
#   it the leader, joined only to the 5 coplanar pentagon vertices, has a flip: its mirror image through the
#   pentagon's plane is vehicle 6's position (the same edge lengths; flip_ambiguity). Not the complete graph
#   (21 edges) as in scenario 1: the 5 pentagon diagonals (7.418 m) add nothing the apex-apex edge does not
#   already fix, and each edge adds to lambda_max(R R^T), the loop gain below (21 edges: 7.0). After a loss control.replan keeps the surviving edges
#   when they pass every check, else re-solves a minimally rigid graph (tests/test_scenario7.py: one follower,
#   then the leader).
# - workspace: centre [20, 5, 12], three obstacles at other places and sizes than scenario 1, each raised so
#   that, inflated by r_c = 6.1, it clears the raised floor: z - (r_m + r_c) > floor_z + r_c = 6.1.
# - gains as scenario 1 (k_E = 0.05): the PPC loop gain k_E Xi^2 lambda_max(R R^T) with Xi = 2 / 0.421 on the
#   flown bounds is 0.05 x 22.6 x 4.44 = 5.0 /s here (scenario 1: 5.6 /s, lambda_max 5), below the 12 /s that
#   limit-cycled over MAVLink.
name: scenario7
description: Seven quadrotors, pentagonal bipyramid (leader and successor at the apexes), five waypoints, flies on after a lost vehicle.
origin:
  latitude_deg: 47.397742
  longitude_deg: 8.545594
  altitude_m: 488.0
workspace:
  center_m: [20.0, 5.0, 12.0]
  radius_m: 40.0                 # wall minus r_c = 33.9 m; start and waypoints are at most 21.1 m from the centre
  floor_z_m: 0.0
  obstacles:
    # eq. 7 spacing: every pair apart > 2 r_c + r_m + r_m' (12.2 + 4.0 = 16.2 m for obstacles 1-2): 17.0 m; 1-3
    # 20.9 > 15.2 m; 2-3 19.7 > 16.2 m
    - {center_m: [12.0, 8.0, 15.0], radius_m: 1.5}    # floor: 15 - (1.5 + 6.1) = 7.4 > 6.1
    - {center_m: [24.0, -4.0, 16.0], radius_m: 2.5}   # floor: 16 - (2.5 + 6.1) = 7.4 > 6.1
    - {center_m: [32.0, 14.0, 15.0], radius_m: 1.5}   # floor: 15 - (1.5 + 6.1) = 7.4 > 6.1
formation:
  # [i, j, d*_ij]; vehicle 0 is the leader (the upper apex), 6 the lower apex, 1-5 the pentagon in order
  edges:
    - [1, 0, 4.502499]           # apex 0 to the pentagon: sqrt(3.9^2 + 2.25^2)
    - [2, 0, 4.502499]
    - [3, 0, 4.502499]
    - [4, 0, 4.502499]
    - [5, 0, 4.502499]
    - [6, 1, 4.502499]           # apex 6 to the pentagon: the same
    - [6, 2, 4.502499]
    - [6, 3, 4.502499]
    - [6, 4, 4.502499]
    - [6, 5, 4.502499]
    - [1, 2, 4.584726]           # the pentagon's sides: 2 x 3.9 x sin 36 deg
    - [2, 3, 4.584726]
    - [3, 4, 4.584726]
    - [4, 5, 4.584726]
    - [5, 1, 4.584726]
    - [6, 0, 4.5]                # apex to apex 2h: the redundant edge that removes the leader's flip
  # hover positions relative to the leader: the bipyramid above (axis tilted 59 deg, pentagon turned 16 deg),
  # rounded to 1 um; the lowest (3) is 3.816 m and vehicle 6 3.857 m below the leader
  offsets_m:
    - [0.0, 0.0, 0.0]
    - [4.372288, -1.074986, 0.00221]
    - [1.275503, -3.897624, -1.858526]
    - [-1.982512, -1.333879, -3.816139]
    - [-0.899291, 3.073242, -3.165274]
    - [3.028191, 3.233247, -0.805404]
    - [2.317671, 0.0, -3.857253]
  # when the leader is lost, the lower apex leads: it holds every other vehicle within 4.5025 m as the leader did
  successors: [6]
  # r_c >= d_i0 + rho_inf + vehicles.radius_m = 4.5025 + 1.1 + 0.4 = 6.0025 m, for the leader and vehicle 6 alike
  enclosing_radius_m: 6.1
  # as scenario 1: 1.6 >= d_c 0.8 + u 0.679 + contact_margin 0.1 = 1.579 m (contact_distance: d_low - u = 0.921 >= 0.9)
  d_low_m: 1.6
  # eq. 17 slack d_up - d* - rho_inf = 9.0 - 4.585 - 1.1 = 3.315 m on the sides; 9.0 leaves a re-solved graph
  # free to use a pentagon diagonal (7.418 < d_up - rho_inf = 7.9 m, admissible in control.replan)
  d_up_m: 9.0
  # as scenario 1 (law margin rho_inf - u = 0.421 m); eq. 16 slack d* - d_low - rho_inf = 4.5 - 1.6 - 1.1 = 1.8 m
  # on the apex-apex edge, the shortest
  rho_inf_m: 1.1
  lambda_per_s: 0.2
  k_e: 0.05                      # loop gain 5.0 /s (see the top)
  feedforward: all
navigation:
  k: 8
  k_nf: 0.75
  normalize: true
  max_speed_m_s: 2.0
  slow_radius_m: 3.0
  max_accel_m_s2: 1.0
  # The waypoint rule is on the centroid (section 4.2, control/law.py) while the navigation steers the LEADER onto
  # the waypoint, so the tolerance must exceed the centroid's distance from the leader: 2.25 m with all seven
  # (the leader is an apex, the centroid the pentagon's centre), 2.34 m after losing a pentagon vertex
  # (|7 c - o_k| / 6), 1.96 m after then losing the leader (vehicle 6 leads four of the pentagon). 3.0 m leaves
  # >= 0.66 m for the centroid's error (the mean of the vehicles' errors). With 1.0 m (scenario 1's) the first
  # flight parked the leader on waypoint 1 for 240 s with the centroid 2.25 m off, and timed out.
  waypoint_tolerance_m: 3.0
  start_m: [0.0, 0.0, 8.0]       # r_c 6.1 above the floor, and vehicle 6 (3.857 m below) 4.14 m up
  waypoints_m:
    - [18.0, 2.0, 9.0]           # 10.4 m from obstacle 1 (inflated 7.6 m), 11.0 m from obstacle 2 (8.6 m)
    - [36.0, 4.0, 9.0]           # 12.3 m from obstacle 3 (7.6 m), 16.0 m from obstacle 2; floor + r_c 6.1 below
    - [26.0, 20.0, 10.0]         # 9.8 m from obstacle 3, 19.1 m from obstacle 1
    # two more, so the mission (about 89 m, 50 s) outlasts bench faults' losses at 20 s and 35 s after engagement
    - [8.0, 22.0, 10.0]          # 15.4 m from obstacle 1; 20.9 m from the workspace centre
    - [0.0, 8.0, 9.0]            # 13.4 m from obstacle 1; 20.4 m from the workspace centre
  hold_after_last_s: 12.0
human:
  max_speed_m_s: 1.5
  frame: world
  timeout_s: 0.5
  deadband: 0.05
  clearance_band_m: [0.5, 2.5]
simulation:
  rate_hz: 100
  max_duration_s: 240            # about 89 m of waypoints at <= 2 m/s plus the 12 s hold, and the re-plans' holds
  log_rate_hz: 20
vehicles:
  count: 7
  system_ids: [1, 2, 3, 4, 5, 6, 7]
  radius_m: 0.4                  # matches sim/hector_quadrotor.yaml airframe.radius_m, as scenario 1
  position_sigma_m: 0.16         # as scenario 1: u = 3 sqrt(2) x 0.16 = 0.679 m
  brake_accel_m_s2: 2.5          # as scenario 1: v_max/a_b = 3.0/2.5 = 1.2 s
# S = min d* - rho_inf - d_c - u = 4.5 - 1.1 - 0.8 - 0.679 = 1.921 m: clearance beyond contact at steady state
safety:
  max_link_loss: 0.25            # as scenario 1
  setpoint_timeout_s: 1.1        # blind_flight_gcs_lost: D = 0.2 x (1.1 + 3.0/2.5) = 0.46 m <= S = 1.921 m
  stale_telemetry_s: 1.0         # detection_before_timeout: 1.0 + 1/20 = 1.05 s <= setpoint_timeout_s 1.1 s
  max_relative_speed_m_s: 0.2    # blind_flight_vehicle_lost: D = 0.2 x 1.05 + 3.0/(2 x 20) = 0.285 m <= S
  contact_margin_m: 0.1          # contact_distance: d_low - u = 1.6 - 0.679 = 0.921 >= 0.8 + 0.1 = 0.9 m
  land_clearance_m: 3.0          # 3 - 0.679 = 2.321 >= 0.9 m, as scenario 1
  # fly on over the rest after a lost vehicle (issue 15): re-plan, restart the bounds, resume the waypoint
  on_vehicle_loss: continue
  # the restarted bounds must contain every current edge error by 0.1 m (control.replan.restart_check)
  restart_margin_m: 0.1
