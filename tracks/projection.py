"""The warm projection of points onto a centre line as one compiled loop: Newton's method on the spline's own coefficients, point by point.

``tracks.geometry.Track.project`` with a guess (every car and wheel patch, every sample) runs
here: the numpy version of the same steps costs a few dozen small array operations per
iteration, about 0.3 ms a car per sample, more than the car's physics. Each point follows exactly
the steps of the numpy version (``Track._newton``): the same clipped Newton step, the same
gradient step beyond the centre of curvature, stopping on its own once its step is below the
tolerance, so its answer does not depend on the other points of the call, and each operation in
the same order, so its answer is the numpy version's to the bit.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy", inline="always")
def _spline(coef, last, ds_m, length_m, s):
    """The cubic's point and its first and second derivatives at ``s`` (as
    ``PeriodicCubic.with_derivatives``, operation for operation)."""
    w = s % length_m
    i = min(int(w / ds_m), last)
    h = w - i * ds_m
    c3x, c2x, c1x, c0x = coef[0, i, 0], coef[1, i, 0], coef[2, i, 0], coef[3, i, 0]
    c3y, c2y, c1y, c0y = coef[0, i, 1], coef[1, i, 1], coef[2, i, 1], coef[3, i, 1]
    return (((c3x * h + c2x) * h + c1x) * h + c0x, ((c3y * h + c2y) * h + c1y) * h + c0y,
            (3.0 * c3x * h + 2.0 * c2x) * h + c1x, (3.0 * c3y * h + 2.0 * c2y) * h + c1y,
            6.0 * c3x * h + 2.0 * c2x, 6.0 * c3y * h + 2.0 * c2y)


@numba.njit(cache=True, error_model="numpy")
def newton(px, py, s_guess, coef, ds_m, length_m, max_step_m, iterations, tolerance_m, s_out,
           n_out):
    """Foot points of points (``px``, ``py``) [P] from ``s_guess`` [P] on the periodic cubic
    with coefficients ``coef`` [4, intervals, 2] (``PeriodicCubic``); writes ``s_out`` (in
    [0, length)) and ``n_out`` (offset, positive left)."""
    last = coef.shape[1] - 1
    for k in range(px.size):
        s = s_guess[k]
        for _ in range(iterations):
            x, y, dx, dy, ddx, ddy = _spline(coef, last, ds_m, length_m, s)
            rx, ry = px[k] - x, py[k] - y
            g = -(rx * dx + ry * dy)
            hess = dx * dx + dy * dy - (rx * ddx + ry * ddy)
            step = -g / hess if hess > 1e-6 else -g
            step = min(max(step, -max_step_m), max_step_m)
            s = s + step
            if abs(step) < tolerance_m:
                break
        s = s % length_m
        if s >= length_m:
            s = 0.0
        x, y, dx, dy, _, _ = _spline(coef, last, ds_m, length_m, s)
        # the offset along the unit left normal, in the numpy version's order of operations (the
        # same bits: a car's state, and so its whole run, does not change with the loop)
        norm = np.sqrt(dx * dx + dy * dy)
        s_out[k] = s
        n_out[k] = (px[k] - x) * -(dy / norm) + (py[k] - y) * (dx / norm)
