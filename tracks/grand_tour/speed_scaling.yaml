# v_ref(s) = speed_scaling * raceline vx_mps (race stack vel_scaler_node: new_vel = wpnt.vx_mps * vel_scaling)
# The open-source race stack runs this map ('f') at 0.5 (global_limit 0.5). The paper's five default-MPC
# speed errors fit 0.75: mean speed 4.29 +- 1.01 m/s against the paper's 4.38 +- 1.04 (README, "Fidelity").
# At 0.76 the default car leaves the track at the grip limit (mu 1.0).
speed_scaling: 0.75
