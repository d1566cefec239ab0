"""Layer 2: the racing-line optimiser, the expert NMPC and the human-proxy drivers."""
