"""Non-code files shipped with trackcoach: bundled tracks, vehicle meshes, racing lines."""
