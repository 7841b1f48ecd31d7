# v_ref(s) = speed_scaling * raceline vx_mps (race stack vel_scaler_node: new_vel = wpnt.vx_mps * vel_scaling)
# Circle: 0.7, the value in the race stack's speed_scaling.yaml for this map.
speed_scaling: 0.7
