"""Layer 1: the MuJoCo world, stepping cars, observations, lap timing, MCAP logs."""
