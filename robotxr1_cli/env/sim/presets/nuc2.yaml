# The NUC2 1:10 car of the ForzaETH race stack (facts from its Pacejka identification),
# plus the actuator limits of the F1TENTH simulator, plus rxr's simulation choices.
name: nuc2
m: 3.54            # [kg]
I_z: 0.05797       # [kg m^2]
l_f: 0.162         # [m] CoG to front axle
l_r: 0.145         # [m] CoG to rear axle
h_cg: 0.014        # [m] CoG height (load transfer)
mu: 1.6            # friction scale; 1.0 is the identified value, see README "Simulator"
pacejka_front: [4.80, 2.16, 0.650, 0.373]   # B, C, D, E
pacejka_rear: [20.0, 1.50, 0.618, 0.0]
steer_max: 0.4189      # [rad]
steer_rate_max: 3.2    # [rad/s]
accel_max: 7.51        # [m/s^2] drive limit
decel_max: 8.26        # [m/s^2] brake limit
length: 0.51           # [m] footprint for wall collisions
width: 0.27            # [m]
blend_v_low: 1.0       # [m/s] below: kinematic model
blend_v_high: 2.0      # [m/s] above: dynamic model
speed_gain: 2.15       # [1/s] P speed loop, 2 a_max / v_max of the F1TENTH simulator
