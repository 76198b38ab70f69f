# Parameter scatter and model-structure families of the Mk.3 fleet class (issue 10), read into
# railsim.variants.VariantRanges. Vehicle n of the class (id mk3-<n:03d>) is ONE deterministic draw,
# seeded by variant_seed = seed_base + n; mk3-000 is the nominal vehicle (configs/vehicles/mk3.yaml, no draw).
# Relative ranges are half-widths of uniform draws around the nominal value. Status tags: [issue] the
# range issue 10 asks for; [assumed] our choice; other sources named on the line.
class_name: mk3
seed_base: 7000                 # [assumed] any fixed positive base; vehicle n draws from default_rng(7000 + n)
# masses and yaw inertias of body, bogies and wheelsets (+-10 %): [issue] fleet scatter of loading and
# equipment; each drawn independently (the axle load, hence the Hertz patch and creep coefficients, follows)
mass_inertia_rel: 0.10
# primary coil and radius-arm bush stiffnesses (+-30 %): [issue]; rubber bush stiffness varies with
# temperature and age by this order (Wickens 2003, ch. 5 [assumed reading])
primary_stiffness_rel: 0.30
# secondary lateral and yaw stiffness and the yaw dampers' series stiffnesses (+-30 %): [issue]
secondary_stiffness_rel: 0.30
# damper coefficients (+-50 %): secondary lateral damping, bush damping, the friction breakout force and
# the viscous/hydraulic yaw-damper coefficient: [issue] (damper wear and friction-face condition)
damper_rel: 0.50
# wheel radius over the wear range [m]: [assumed] 914 mm new (paper Table I r0 = 0.457 m) to about
# 840 mm at the last reprofiling, the usual range of UK coaching-stock wheels
wheel_radius_m: [0.420, 0.457]
# equivalent conicity [-]: [issue] 0.05-0.40, new to hollow-worn wheels (UIC 518 / EN 14363 assess
# vehicles over this range). The gravitational stiffness follows it at the nominal ratio
# K_gy / lambda = 0.65 MN/m / 0.131 (railsim.variants: both grow with the contact-angle difference of
# the profile pair, Wickens 2003 ch. 2) [assumed]
conicity: [0.05, 0.40]
# bogie accelerometer position along the bogie, +- from its nominal 1.0 m ahead of the centre [m]: [issue]
accelerometer_offset_m: 0.5
# sensor noise density and bias spread, log-uniform factors per sensor kind [-]: [issue] 0.5-3x; the
# nominal values and their sources are in configs/sensors.yaml (ASM330LHH class MEMS, [modena])
noise_density_factor: [0.5, 3.0]
bias_std_factor: [0.5, 3.0]
# Model-structure families, each a literature alternative:
# yaw damper (railsim.dynamics.PlanViewModel):
#   friction  - elasto-plastic friction element, stiffness in series with a Coulomb slider in Bouc-Wen form
#               (Wen 1976, J. Eng. Mech. 102); today's model, the Mk.3 BT10's friction yaw damper
#   viscous   - linear viscous damper F = c v (Wickens 2003, ch. 4: the textbook yaw damper)
#   hydraulic - viscous damper in series with its end-mount stiffness, a Maxwell element, one extra state per
#               damper (Alonso, Gimenez & Gomez, "Yaw damper modelling and its influence on railway dynamic
#               stability", Vehicle System Dynamics 49 (2011) 1367-1387)
#   blowoff   - the hydraulic damper with its relief (blow-off) valve: bilinear damping, c_d up to the blow-off
#               force and yaw_damper_blowoff_ratio x c_d above it (the same source: real yaw dampers saturate
#               this way). A second nonlinear damper, so that leaving the friction damper out of training
#               still trains on a damper whose force saturates
damper_models: [friction, viscous, hydraulic, blowoff]
# creep law (railsim.dynamics):
#   polach     - Polach, Wear 258 (2005) 992-1000 (today's), falling friction with slip speed
#   kalker_she - Kalker's linear coefficients (Kalker 1990), reduced to the level's initial slope, with the
#                Shen-Hedrick-Elkins saturation (Shen, Hedrick & Elkins, Proc. 8th IAVSD Symp. 1983, 591-605):
#                Johnson-Vermeulen's cubic, full slip at 3x the linear force's ratio to mu Q
#   kalker_carter - the same reduced Kalker law with Carter's exact two-dimensional saturation, a parabola
#                with full slip at 2x (Carter, "On the action of a locomotive driving wheel", Proc. R. Soc.
#                Lond. A 112 (1926) 151-157; Johnson, Contact Mechanics (1985) sec. 8.2). A third law, so
#                that a leave-one-creep-law-out split still trains on two saturation shapes
creep_models: [polach, kalker_she, kalker_carter]
# cycle: vehicle n takes damper_models[(n-1) % 4] and creep_models[((n-1) // 4) % 3], so vehicles 1-12 hold
# every damper x creep combination once [assumed: what a leave-one-family-out split needs]
family_assignment: cycle
# a draw whose linear critical speed (dry or very low, railsim.linear) is below this is drawn again [km/h]:
# [assumed] 220 km/h maximum grid speed + 20 km/h; a fleet reprofiles a coach that hunts in service
min_critical_speed_kmh: 240.0
max_redraws: 200                # [assumed]
