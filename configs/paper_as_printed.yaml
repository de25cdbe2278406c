# Section 4.2 of the paper exactly as printed. `formation check` must refuse it (ERRATA.md):
# - distances d10 = h/3, d30 = d40 = 2h/3 (h = 2.45) with d13 = 3 break the triangle inequality
#   (0.817 + 1.633 = 2.45 < 3): no realization exists, best fit residuals up to 0.35 m;
# - eq. 17 as printed: rho_up(0) = d_low - d* < 0;
# - eq. 16 does not decrease on edge (1,0): d* - d_low = 0.317 < rho_inf = 0.55;
# - inflated obstacle 3 (|[30,0,12]| + 2 + 3.5 = 37.81) crosses the shrunk wall (40 - 3.5 = 36.5);
# - raw K_NF * grad phi with K_NF = 0.75 stalls the leader.
# Values the paper does not give (chosen here, not from the paper):
# - floor_z_m: the paper models no ground; 0.0 (mission z = 0 is the ground);
# - start_m: the paper gives no start position; [0, 0, 6];
# - no offsets_m: the initial configuration is the best least-squares realization.
name: paper_as_printed
description: Scenario 1 of section 4.2 exactly as printed (distances, graph, workspace, gains).
origin:
  latitude_deg: 47.397742
  longitude_deg: 8.545594
  altitude_m: 488.0
workspace:
  center_m: [0.0, 0.0, 0.0]
  radius_m: 40.0
  floor_z_m: 0.0  # not in the paper (it has no ground)
  obstacles:
    - {center_m: [10.0, 0.0, 4.0], radius_m: 2.0}
    - {center_m: [20.0, 20.0, 8.0], radius_m: 2.0}
    - {center_m: [30.0, 0.0, 12.0], radius_m: 2.0}
formation:
  # [i, j, d*_ij]; vehicle 0 is the leader; h = 2.45, a = 3.0
  edges:
    - [1, 0, 0.8166666666666667]  # h/3
    - [1, 2, 3.0]
    - [1, 3, 3.0]
    - [1, 4, 3.0]
    - [2, 3, 3.0]
    - [2, 4, 3.0]
    - [3, 0, 1.6333333333333333]  # 2h/3
    - [3, 4, 3.0]
    - [4, 0, 1.6333333333333333]  # 2h/3
  enclosing_radius_m: 3.5
  d_low_m: 0.5
  d_up_m: 4.5
  rho_inf_m: 0.55
  lambda_per_s: 0.2  # exp(-t/5)
  k_e: 0.1
  feedforward: leader  # eq. 18 as printed
  upper_bound: as_printed  # eq. 17 as printed
navigation:
  k: 5
  k_nf: 0.75
  normalize: false  # eq. 10 as printed: raw K_NF * grad phi
  waypoint_tolerance_m: 1.0
  start_m: [0.0, 0.0, 6.0]  # not in the paper
  waypoints_m:
    - [20.0, 4.0, 10.0]
    - [30.0, -8.0, 10.0]
    - [20.0, 28.0, 10.0]
vehicles:
  count: 5
