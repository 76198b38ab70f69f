# BR Mk.3 coach, plan-view parameters.
# Source: the seed paper's Table I ("Mk.3 coach interpreted parameters") unless marked.
# Status tags: [paper] Table I; [standard] textbook value; [datasheet] Mk3 data sheet;
# [assumed] our best reading (docs/design.md 3.1): change only with a source, and say so here.
name: mk3
body_mass_kg: 24380                    # [paper] m_v
body_yaw_inertia_kg_m2: 1129740        # [paper] I_v
bogie_mass_kg: 2130                    # [paper] m_b
bogie_yaw_inertia_kg_m2: 2870          # [paper] I_b
wheelset_mass_kg: 1475                 # [paper] m_w
wheelset_yaw_inertia_kg_m2: 910        # [paper] I_w
wheel_radius_m: 0.457                  # [paper] r_0
conicity: 0.131                        # [paper] lambda (sec. III-A)
contact_semi_distance_m: 0.75          # [standard] l, half the contact-point spacing
gravitational_stiffness_N_m: 650000.0  # [assumed] K_gy per wheelset, docs/design.md 3.3 (contact-angle parameter 3-8 gives 0.3-0.9 MN/m)
bogie_semi_wheelbase_m: 1.3            # [assumed +-0.05] a, BT10 2.6 m wheelbase
bogie_semi_spacing_m: 8.0              # [datasheet] L, 16.0 m bogie centres
primary_lateral_arm_m: 1.0             # [assumed] b1, primary spring lateral semi-spacing
yaw_damper_arm_m: 1.2                  # [assumed] secondary yaw damper lateral arm
bogie_accelerometer_offset_m: 1.0          # [assumed] bogie-frame lateral accelerometer 1.0 m ahead of the bogie centre (towards its leading wheelset): the simulator places it there, the KBF measurement model reads it
secondary_lateral_stiffness_N_m: 197000     # [paper] k_y2, per bogie
secondary_lateral_damping_N_s_m: 40000      # [paper] f_y2, per bogie
secondary_yaw_stiffness_Nm_rad: 175000      # [paper] k_psi2 (Table I gives "Nm"; read as N m/rad)
yaw_damper_breakout_N: 11860                # [paper] f_psi2 friction breakout force
yaw_damper_stiffness_N_m: 2.0e6             # [assumed] series stiffness of the elasto-plastic friction element (docs/design.md 3.5): breakout at ~6 mm of damper travel
yaw_dampers_per_bogie: 1                    # [assumed] one friction element of the given breakout per bogie, acting at the arm
primary_longitudinal_stiffness_N_m: 204800  # [paper] k_x1, coil, per side
primary_lateral_stiffness_N_m: 204800       # [paper] k_y1, coil, per side
primary_longitudinal_damping_N_s_m: 0       # [paper] f_x1
primary_lateral_damping_N_s_m: 0            # [paper] f_y1
bush_longitudinal_stiffness_N_m: 15696000   # [paper] k_x1b, radius-arm bush, in PARALLEL with the coil (docs/design.md 3.1)
bush_lateral_stiffness_N_m: 15456000        # [paper] k_y1b
bush_longitudinal_damping_N_s_m: 19400      # [paper] f_x1b
bush_lateral_damping_N_s_m: 13200           # [paper] f_y1b
rail_crown_radius_m: 0.30                   # [assumed] docs/design.md 3.4, rail head crown radius for Hertz
youngs_modulus_Pa: 2.10e11                  # [standard] steel
poisson_ratio: 0.3                          # [standard] steel
# Model-structure families (issue 10; configs/variants.yaml draws them per vehicle, docs/simulator.md):
damper_model: friction                      # friction | viscous | hydraulic: the BT10's elasto-plastic friction yaw damper (above)
creep_model: polach                         # polach | kalker_she
# [assumed] the viscous / hydraulic yaw-damper alternatives: a 300 kN s/m coefficient, the order of the
# equivalent linear damping of the 11.86 kN friction element at ~1 mm, 3 Hz damper motion
# (4 F_b / (pi omega X) ~ 0.7 MN s/m, taken at half), and a 10 MN/m end-mount (rubber bush + oil)
# series stiffness for the hydraulic damper's Maxwell element (Alonso, Gimenez & Gomez, VSD 49 (2011),
# structure; value assumed)
yaw_damper_damping_N_s_m: 3.0e+5
yaw_damper_series_stiffness_N_m: 1.0e+7
# [assumed] the blowoff damper (damper_model: blowoff): the hydraulic one whose relief valve opens at
# 10 mm/s of damper speed (3 kN with 300 kN s/m) and damps at 10 % of c_d beyond it: the bilinear
# force-velocity law of yaw dampers with blow-off valves (Alonso, Gimenez & Gomez, VSD 49 (2011):
# structure; values assumed). Opening at the friction breakout force (11.86 kN, 40 mm/s) was tried: the
# damper speed on our grid is 4-22 mm/s RMS, so that valve opened in 0-5 % of the time and the family
# was the hydraulic one (measured on 20 s runs, 100-220 km/h)
yaw_damper_blowoff_speed_m_s: 0.01
yaw_damper_blowoff_ratio: 0.1
