"""Layer 1: the MuJoCo world, stepping cars, the driver contract and its observations, lap timing, the session loop, MCAP logs."""
