"""How the viewer serves and draws: ``ViewerConfig``, apart from the viewer so that the command line reads its defaults without importing the browser stack."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ViewerConfig:
    """How the viewer serves and draws.

    Attributes:
      host: address to listen on (loopback unless told otherwise).
      port: port to listen on (viser takes the next free one if it is busy).
      frame_rate_hz: replay updates per second while playing.
      chart_rate_hz: telemetry cursor updates per second while playing (each resends a chart).
      trail_s: seconds of driving the trail shows behind the car.
      telemetry_ds_m: station spacing of the telemetry charts.
      terrain_cell_m: grid spacing of the drawn terrain (the simulated one is finer).
      caption_s: how long an instruction's caption stays up after it was spoken.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    frame_rate_hz: float = 25.0
    chart_rate_hz: float = 4.0
    trail_s: float = 20.0
    telemetry_ds_m: float = 2.0
    terrain_cell_m: float = 4.0
    caption_s: float = 3.0
