# Scenario 2 of the paper: scenario 1 plus scripted human velocity commands (figure 14).
# The human profile is mission time after engagement; `formation joystick configs/scenario2.yaml` replays it.
# Everything else is scenario 1 (see configs/scenario1.yaml for what changed from the paper).
name: scenario2
description: Scenario 1 with a human pushing the leader south on leg 1 and west on leg 3.
origin:
  latitude_deg: 47.397742
  longitude_deg: 8.545594
  altitude_m: 488.0
workspace:
  center_m: [15.0, 10.0, 12.0]
  radius_m: 40.0
  floor_z_m: 0.0
  obstacles:
    # raised from z = 10 (r_c 4.6): obstacle_floor needs z - (r_m + r_c) = z - 6.6 > floor_z + r_c = 4.6
    - {center_m: [10.0, 0.0, 12.0], radius_m: 2.0}
    - {center_m: [20.0, 20.0, 12.0], radius_m: 2.0}
    - {center_m: [30.0, 0.0, 12.0], radius_m: 2.0}
formation:
  # [i, j, d*_ij]; vehicle 0 is the leader
  edges:
    - [1, 0, 3.061862]
    - [2, 0, 3.061862]
    - [3, 0, 3.061862]
    - [4, 0, 3.061862]
    - [1, 2, 5.0]
    - [1, 3, 5.0]
    - [1, 4, 5.0]
    - [2, 3, 5.0]
    - [2, 4, 5.0]
    - [3, 4, 5.0]
  # initial hover positions relative to the leader: tetrahedron on alternate cube corners
  # (+-a/(2 sqrt 2) = +-1.767767 m for edge a = 5), so every vehicle stands on the ground at its own (x, y)
  offsets_m:
    - [0.0, 0.0, 0.0]
    - [1.767767, 1.767767, 1.767767]
    - [1.767767, -1.767767, -1.767767]
    - [-1.767767, 1.767767, -1.767767]
    - [-1.767767, -1.767767, 1.767767]
  # r_c >= d_i0 + rho_inf + vehicles.radius_m = 3.062 + 1.1 + 0.4 = 4.562 m: the sphere holds every
  # vehicle (not just its centre) even at the steady-state bound; it inflates obstacles, wall and floor
  enclosing_radius_m: 4.6
  # contact distance 2 x vehicles.radius_m = 0.8 m; the true distance may be u = 0.679 m below the
  # estimate the law keeps above d_low: 1.6 >= 0.8 + u 0.679 + contact_margin 0.1 = 1.579 m
  # (contact_distance: d_low - u = 0.921 >= 0.9 m)
  d_low_m: 1.6
  # the law flies d_up - u = 5.821 m; eq. 17 slack d_up - d* - rho_inf = 6.5 - 5.0 - 1.1 = 0.4 m on the
  # follower edges (the same on the flown bounds: 5.821 - 5.0 - 0.421)
  d_up_m: 6.5
  # true edge error = estimated error + estimate error: u = 0.679 m of the bound is the estimate's, the law
  # flies rho_inf - u = 0.421 m. That law margin must hold what the 20 Hz, rate-limited loop cannot follow
  # of the estimates (about 0.06 m RMS per edge: white noise and the fast part of the wander): with 0.95
  # (margin 0.271 m) one in three MAVLink flights (--seed 0-2) landed on an estimate swing of 0.3 m; with
  # 1.1 the bound ratio of the estimates stayed <= 0.71 in 7 flights (both autopilots). Limits: eq. 16
  # slack d* - d_low - rho_inf = 3.062 - 1.6 - 1.1 = 0.362 m on the leader edges, and S >= 0.44 m below
  # (blind_flight_gcs_lost) needs rho_inf <= 1.142 m
  rho_inf_m: 1.1
  lambda_per_s: 0.2
  k_e: 0.05
  feedforward: all
navigation:
  k: 8
  k_nf: 0.75
  normalize: true
  max_speed_m_s: 2.0
  slow_radius_m: 3.0
  max_accel_m_s2: 1.0
  waypoint_tolerance_m: 1.0
  start_m: [0.0, 0.0, 6.0]
  waypoints_m:
    - [20.0, 4.0, 10.0]
    - [30.0, -8.0, 10.0]
    - [20.0, 28.0, 10.0]
  hold_after_last_s: 12.0
human:
  max_speed_m_s: 1.5
  frame: world
  timeout_s: 0.5
  deadband: 0.05
  clearance_band_m: [0.5, 2.5]
  # u(t) in the mission frame (ENU, m/s): each segment holds a constant velocity
  profile:
    - {t_s: 1.0, duration_s: 9.0, velocity_m_s: [0.0, -1.5, 0.0]}
    # on leg 3 (about 30 s long): the 5 m formation reaches waypoint 2 at t = 33.4 s in process and at
    # 34-36.5 s over MAVLink (29.2 s with the old 3 m one, which started this push at 32 s); 40 s is
    # after it in every run
    - {t_s: 40.0, duration_s: 10.0, velocity_m_s: [-1.5, 0.0, 0.0]}
simulation:
  rate_hz: 100
  max_duration_s: 240
  log_rate_hz: 20
vehicles:
  count: 5
  system_ids: [1, 2, 3, 4, 5]
  radius_m: 0.4                  # matches sim/hector_quadrotor.yaml airframe.radius_m (arm 0.275 + propeller 0.127)
  # formation sim reports GPS-grade estimates by default (--position-noise gps, sim/estimator.py): per axis
  # 0.102 m horizontal, 0.153 m vertical; 0.16 is the vertical rounded up: u = 3 sqrt(2) x 0.16 = 0.679 m
  position_sigma_m: 0.16
  brake_accel_m_s2: 2.5          # below the airframe's 3.0 (vertical) / 5.0 (horizontal) m/s^2: v_max/a_b = 3.0/2.5 = 1.2 s
# S = min d* - rho_inf - d_c - u = 3.062 - 1.1 - 0.8 - 0.679 = 0.483 m: clearance beyond contact at steady state
safety:
  # frames travel several to a datagram and a lost datagram loses them all: a 10 % datagram loss reads
  # 10 +- 3 % over the 500-frame window; 25 % keeps such links flying and still holds at 30 %
  max_link_loss: 0.25
  setpoint_timeout_s: 1.1        # blind_flight_gcs_lost: D = 0.2 x (1.1 + 3.0/2.5) = 0.46 m <= S = 0.483 m
  # a vehicle is silent after stale/2 = 0.5 s without a position (10 lost datagrams in a row at 20 Hz: at
  # 10 % loss never; 0.25 s aborted 1 loss10 flight in 10), lost after 1 s
  stale_telemetry_s: 1.0         # detection_before_timeout: T_det + 1/f = 1.0 + 1/20 = 1.05 s <= setpoint_timeout_s 1.1 s
  max_relative_speed_m_s: 0.2    # blind_flight_vehicle_lost: D = 0.2 x 1.05 + 3.0/(2 x 20) = 0.285 m <= S (and 0.46 m above)
  contact_margin_m: 0.1          # contact_distance: d_low - u = 1.6 - 0.679 = 0.921 >= d_c + m = 0.8 + 0.1 = 0.9 m
  # the others come down vertically 3 m (horizontally) clear of a lost or faulty vehicle: 3 - 0.679 >= 0.9 m
  land_clearance_m: 3.0
