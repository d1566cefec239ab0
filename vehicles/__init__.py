"""Layer 0: vehicle parameters, the MJCF vehicle, tyre, powertrain, brake and aero models."""

# the default vehicle of every command and configuration
DEFAULT_VEHICLE = "lc500"

