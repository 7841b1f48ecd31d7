"""Controllers: the CasADi MPC."""
