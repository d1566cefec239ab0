"""Aerodynamic drag and lift on the body from its forward speed."""

from __future__ import annotations

import numpy as np

from vehicles.params import Aero


def aero_forces(aero: Aero, vx_mps):
    """(drag force along body x, front-axle lift, rear-axle lift), each [cars], in newtons.

    Drag opposes forward motion; lift is positive upward (it unloads the tyres for Cl > 0).
    """
    q = 0.5 * aero.air_density_kgpm3 * aero.frontal_area_m2 * vx_mps * np.abs(vx_mps)
    drag = -aero.drag_coefficient * q
    lift = aero.lift_coefficient * np.abs(q)
    return drag, lift * aero.front_lift_fraction, lift * (1.0 - aero.front_lift_fraction)
