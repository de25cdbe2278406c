# Vehicle file: hector_quadrotor, the simulator used in the paper (section 4.2).
# Units are in the key names. Every value carries its source:
#   [hq-urdf]  hector_quadrotor_description/urdf/quadrotor_base.urdf.xacro (mass, inertia)
#   [hq-prop]  hector_quadrotor_model/param/robbe_2827-34_epp1045.yaml (CT0s = 1.538e-5, l_m = 0.275)
#   [hq-aero]  hector_quadrotor_model/param/quadrotor_aerodynamics.yaml (C_mxy, C_mz); the force
#              drag C_wxy = 0.12, C_wz = 0.10 is the paper's setup as summarised in ERRATA.md
#   [hq-lim]   hector_quadrotor_controllers/params/limits.yaml (force/torque/tilt/speed limits)
#   [hq-ctl]   hector_quadrotor_controller/params/controller.yaml (cascade gains)
#   [ours]     not in hector_quadrotor: chosen for this simulator, reason given beside the value
airframe:
  mass_kg: 1.477                       # [hq-urdf], ERRATA.md
  inertia_kg_m2: [0.01152, 0.01152, 0.0218]   # [hq-urdf] diagonal ixx, iyy, izz (FRD body axes)
  arm_length_m: 0.275                  # [hq-prop] l_m, centre to rotor axis
  frame: "+"                           # paper eq. 2 (M_M has the + layout: 1 front, 2 right, 3 back, 4 left)
  radius_m: 0.4                        # [ours] collision sphere: arm 0.275 + 10-inch propeller radius 0.127
  gravity_m_s2: 9.80665                # standard gravity
rotors:
  thrust_coeff: 1.538190483976698e-5   # N/(rad/s)^2, [hq-prop] CT0s; hover at 485 rad/s
  torque_coeff: 2.2e-7                 # N m/(rad/s)^2, [ours] C_Q/C_T = 0.0143 m, typical of 10x4.5 props
  motor_time_constant_s: 0.025         # [ours] first-order lag of a 10-inch brushless rotor (20-50 ms typical)
  motor_min_rad_s: 100.0               # [ours] armed idle speed (thrust 0.6 N total: no lift)
  motor_max_rad_s: 800.0               # [ours] 39.4 N total: headroom above the 30 N thrust limit for torque
aerodynamics:
  drag_coeff_xy: 0.12                  # N/(m/s)^2 body x, y, on air-relative speed, ERRATA.md (C_wxy)
  drag_coeff_z: 0.10                   # N/(m/s)^2 body z, ERRATA.md (C_wz); terminal fall 12.0 m/s
  drag_moment_coeff_xy: 0.074156208    # N m/(rad/s)^2, [hq-aero] C_mxy
  drag_moment_coeff_z: 0.050643264     # N m/(rad/s)^2, [hq-aero] C_mz
limits:
  max_thrust_n: 30.0                   # [hq-lim] wrench.force.z.max
  max_torque_xy_n_m: 10.0              # [hq-lim] wrench.torque.x/y.max
  max_torque_z_n_m: 1.0                # [hq-lim] wrench.torque.z.max
  max_tilt_rad: 0.5                    # [hq-lim] pose.orientation.x/y.max (28.6 deg)
  max_horizontal_speed_m_s: 6.0        # [hq-lim] twist.linear.x/y.max
  max_climb_m_s: 5.0                   # [hq-lim] twist.linear.z.max
  max_descent_m_s: 3.0                 # [ours] slower than climb: stay out of the vortex ring state
  max_yaw_rate_rad_s: 3.14             # [hq-lim] twist.angular.z.max; the yaw drag C_mz caps it near 2.0 in practice
  max_roll_pitch_rate_rad_s: 4.0       # [ours] caps the attitude loop's rate demand
  max_horizontal_accel_m_s2: 5.0       # [ours] velocity-reference shaping (a step becomes a ramp); tilt allows 5.4
  max_vertical_accel_m_s2: 3.0         # [ours]
controller:
  # position P -> velocity setpoint ([hq-ctl] pose xy k_p = 2.0)
  pos_kp_xy_per_s: 1.5                 # [ours] softer than hector's 2.0: no overshoot on long moves
  pos_kp_z_per_s: 1.5                  # [ours]
  # velocity PI -> acceleration ([hq-ctl] twist linear: k_p 5, k_i 1, limit 10 m/s^2)
  vel_kp_xy_per_s: 3.0                 # [ours] tuned: 1 m/s step settles (5 %) in 0.3 s, overshoot 3 %
  vel_ki_xy_per_s2: 2.0                # [ours] [hq-ctl] has k_i = 1.0; 2.0 rejects a 5 m/s wind step in ~6 s
  vel_kp_z_per_s: 4.0                  # [ours] tuned as above
  vel_ki_z_per_s2: 2.0                 # [ours]
  vel_i_limit_m_s2: 5.0                # [ours] anti-windup clamp on the integral term (8 m/s of wind drag)
  # attitude P -> body rate setpoint; rate PID -> angular acceleration, times inertia -> torque
  att_kp_rp_per_s: 12.0                # [ours] tilt step: 90 % in 0.17 s, overshoot 1 %
  att_kp_yaw_per_s: 2.5                # [ours]
  rate_kp_rp_per_s: 40.0               # [ours] with the D term below; limited by the 25 ms motor lag
  rate_ki_rp_per_s2: 10.0              # [ours]
  rate_kd_rp: 0.5                      # [ours] gain on the measured angular acceleration (dimensionless)
  rate_kp_yaw_per_s: 5.0               # [hq-ctl] angular/z k_p = 5.0
  rate_ki_yaw_per_s2: 0.0              # [ours] hector 2.5; the drag-moment feed-forward removes the steady
                                       # error, and an integrator here winds up on every heading step
  rate_i_limit_rad_s2: 20.0            # [ours] anti-windup clamp on the rate integral term
