"""What drives the cars: the observation a driver sees at each sample and the ``Driver`` contract the simulation loop drives with.

Apart from ``sim.run``'s loop, and importing nothing heavy, so that the contracts built on it
(``coach.instructions``' students and teachers) cost nothing to name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from sim.cars import CarState, Controls
    from sim.laps import TrackPosition


@dataclass
class Observation:
    """What a driver sees at one sample.

    Attributes:
      state: the cars' state.
      position: the cars' track position (s, n, lap, wheels off).
    """

    state: CarState
    position: TrackPosition


LogMessage = tuple[int, str, float, dict]
"""A message a driver wants in a car's log: (car, topic, time in s, message)."""


class Driver(Protocol):
    """What drives the cars: ``act`` gives the controls for an observation; ``messages`` what
    it wants logged since its last call (a coach's instructions). A driver that logs nothing
    subclasses this and keeps the empty ``messages``.

    Attributes:
      name: the driver's name, for the log's metadata.
    """

    name: str

    def act(self, obs: Observation) -> Controls: ...

    def messages(self) -> list[LogMessage]:
        return []
