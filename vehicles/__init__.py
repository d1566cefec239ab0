"""Layer 0: vehicle parameters, the MJCF vehicle, tyre, powertrain, brake and aero models."""
