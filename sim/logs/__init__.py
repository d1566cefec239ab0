"""MCAP run logs: the schemas of DESIGN.md, the atomic writer, the 3D panel's messages, the readers."""
