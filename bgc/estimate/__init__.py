"""Parameter estimators from easily measured data (pressures, link angles)."""
