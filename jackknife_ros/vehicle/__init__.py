"""The vehicle as the observer knows it: parameters, tire lateral force, linear and nonlinear
planar models, quasi-static load transfer (spec ``models.md`` §1–3)."""
