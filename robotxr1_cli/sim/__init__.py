"""Vehicle simulator: dynamic single-track model with Pacejka tyres, blended to kinematic at low speed."""
