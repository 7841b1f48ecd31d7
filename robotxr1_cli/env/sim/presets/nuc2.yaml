# The NUC2 1:10 car of the ForzaETH race stack (its Pacejka identification, NUC2_pacejka.yaml)
# and the F1TENTH simulator that drives it (f1tenth_simulator: compute_accel, the steering buffer).
name: nuc2
m: 3.54            # [kg]
I_z: 0.05797       # [kg m^2]
l_f: 0.162         # [m] CoG to front axle
l_r: 0.145         # [m] CoG to rear axle
h_cg: 0.014        # [m] CoG height (load transfer)
mu: 1.0            # friction, as identified
pacejka_front: [4.80, 2.16, 0.650, 0.373]   # B, C, D, E
pacejka_rear: [20.0, 1.50, 0.618, 0.0]
steer_max: 0.4189      # [rad]
steer_rate_max: 3.2    # [rad/s]
accel_max: 3.0         # [m/s^2] simulator a_max
decel_max: 3.0         # [m/s^2] simulator |a_min|: full braking whenever faster than the command
length: 0.51           # [m] footprint for wall collisions
width: 0.27            # [m]
blend_v_center: 3.0    # [m/s] kinematic/dynamic blend 0.5 (1 + tanh((v - center) / width))
blend_v_width: 1.0     # [m/s]
speed_gain: 0.6        # [1/s] P speed loop, 2 a_max / max_speed (max_speed 10)
steer_delay_s: 0.05    # [s] the 5-sample steering buffer at the 100 Hz pose update
