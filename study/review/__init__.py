"""Reviewing runs: a session log made ready to replay, and the browser viewer that replays it."""
