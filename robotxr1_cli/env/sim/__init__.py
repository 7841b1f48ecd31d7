"""Vehicle simulator: dynamic single-track model with Pacejka tyres, blended to kinematic at low speed.

``vehicle`` (the frozen preset), ``dynamics`` (pure f(x, u, p) and the
integrator), ``simulator`` (stepping, Frenet odometry, IMU, collisions).
"""
