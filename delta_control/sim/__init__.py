"""The simulated robot: MJCF model, AC servo drives, DeltaSim, the in-process lockstep loop."""
