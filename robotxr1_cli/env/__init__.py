"""The driving environment: tracks, the vehicle simulator, the MPC, rollouts, behaviours and metrics.

Owns everything between a parameter dict and the numbers the paper reports:
``tracks`` (Frenet frame, race-stack loader), ``trackgen`` (the built-in
oval), ``sim/`` (plant and sensors), ``mpc`` (CasADi RTI on HPIPM),
``rollout`` (the paper's protocol and the worker pool), ``behaviours`` (the
prompt sets B and B') and ``metrics`` (E_C, E_V, E_R, E_S, improvement).

May import: numpy, scipy, casadi, yaml and the shared leaves (``params``,
``errors``, ``paths``, ``files``). Never torch, transformers or llama_cpp.
``behaviours`` alone loads neither numpy nor casadi.
"""
