"""Tyre forces: Pacejka's Magic Formula with combined slip, load sensitivity and transient slip.

Slip is carried as tyre-carcass deflection states with a relaxation length: the deflection
relaxes towards the steady-state slip at a rate |vx| / relaxation_length, so at standstill it
becomes a spring that holds the car (no creep, no division by zero), and at speed it is the
usual first-order lag of the Magic Formula's slip. Below a few metres per second a damping term
on the slip velocity takes over from the vanishing relaxation damping. Every function is a pure
function of arrays of any leading shape ([cars, wheels] on the simulation's hot path).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from vehicles.params import Tyres

# Below this speed the low-speed damping fades in (and the relaxation damping fades out).
LOW_SPEED_MPS = 3.0
ROLLING_RESISTANCE_SPEED_MPS = 0.5


def _magic(x, b, c, d, e):
    bx = b * x
    return d * np.sin(c * np.arctan(bx - e * (bx - np.arctan(bx))))


def peak_slip(b: float, c: float, e: float) -> float:
    """Slip at which a pure-slip Magic Formula curve peaks."""
    target = np.pi / (2.0 * c)
    return brentq(lambda x: np.arctan(b * x - e * (b * x - np.arctan(b * x))) - target, 1e-6, 5.0)


@dataclass(frozen=True)
class TyreModel:
    """Per-wheel Magic Formula coefficients, arrays broadcasting against [..., wheels].

    Attributes:
      bx, cx, ex: longitudinal stiffness, shape and curvature factors.
      by, cy, ey: lateral stiffness, shape and curvature factors.
      mu_x: longitudinal peak friction at the nominal load.
      mu_y: lateral peak friction at the nominal load.
      kappa_peak: slip ratio at the longitudinal peak.
      alpha_peak: slip (tan of the slip angle) at the lateral peak.
      nominal_load_n: load at which mu_x and mu_y hold.
      load_sensitivity: fall of friction per unit of load above nominal, relative.
      relaxation_length_m: distance the carcass deflection takes to build up.
      rolling_resistance: rolling resistance force per unit load.
    """

    bx: float
    cx: float
    ex: float
    by: float
    cy: float
    ey: float
    mu_x: float
    mu_y: float
    kappa_peak: float
    alpha_peak: float
    nominal_load_n: float
    load_sensitivity: float
    relaxation_length_m: float
    rolling_resistance: float

    @classmethod
    def from_params(cls, t: Tyres) -> TyreModel:
        return cls(bx=t.bx, cx=t.cx, ex=t.ex, by=t.by, cy=t.cy, ey=t.ey, mu_x=t.mu_x, mu_y=t.mu_y,
                   kappa_peak=peak_slip(t.bx, t.cx, t.ex), alpha_peak=peak_slip(t.by, t.cy, t.ey),
                   nominal_load_n=t.nominal_load_n, load_sensitivity=t.load_sensitivity,
                   relaxation_length_m=t.relaxation_length_m,
                   rolling_resistance=t.rolling_resistance)

    def friction(self, fz_n, mu_surface):
        """Peak friction coefficient scale at load ``fz_n`` on a surface of friction ``mu_surface``."""
        dfz = (fz_n - self.nominal_load_n) / self.nominal_load_n
        return mu_surface * np.clip(1.0 - self.load_sensitivity * dfz, 0.3, 1.5)

    def steady_forces(self, fz_n, kappa, alpha, mu_surface=1.0):
        """Combined-slip forces (fx, fy) for slip ratio ``kappa`` and lateral slip ``alpha``.

        ``alpha`` is signed so that positive slip gives positive (leftward) force. Combined slip
        by normalised slip: each direction's share of the resultant follows its share of the
        slip measured in peak slips, which bounds the force by the friction ellipse.
        """
        scale = self.friction(fz_n, mu_surface) * np.maximum(fz_n, 0.0)
        sx = kappa / self.kappa_peak
        sy = alpha / self.alpha_peak
        rho = np.sqrt(sx * sx + sy * sy)
        safe = np.maximum(rho, 1e-9)
        fx = _magic(rho * self.kappa_peak, self.bx, self.cx, self.mu_x, self.ex) * scale * sx / safe
        fy = _magic(rho * self.alpha_peak, self.by, self.cy, self.mu_y, self.ey) * scale * sy / safe
        return fx, fy

    def slip_stiffness(self, fz_n, mu_surface=1.0):
        """(longitudinal, lateral) force per unit slip at zero slip."""
        scale = self.friction(fz_n, mu_surface) * np.maximum(fz_n, 0.0)
        return self.bx * self.cx * self.mu_x * scale, self.by * self.cy * self.mu_y * scale


@dataclass
class TyreOutput:
    """Forces and slips of a set of wheels after one step.

    Attributes:
      fx_n: longitudinal force in the tyre frame (forward positive).
      fy_n: lateral force in the tyre frame (left positive).
      kappa: transient slip ratio (driving positive).
      alpha: transient lateral slip, tan of the slip angle signed as the force.
      deflection_x_m: carcass deflection state, longitudinal.
      deflection_y_m: carcass deflection state, lateral.
    """

    fx_n: np.ndarray
    fy_n: np.ndarray
    kappa: np.ndarray
    alpha: np.ndarray
    deflection_x_m: np.ndarray
    deflection_y_m: np.ndarray


def _relax(defl, slip_speed, rate, dt_s):
    """Exact step of d(defl)/dt = -slip_speed - rate * defl over dt (rate >= 0, held constant)."""
    x = rate * dt_s
    decay = np.exp(-x)
    phi = np.where(x > 1e-6, -np.expm1(-x) / np.maximum(x, 1e-12), 1.0 - 0.5 * x)
    return defl * decay - slip_speed * dt_s * phi


def tyre_step(model: TyreModel, fz_n, vx_mps, vy_mps, omega_radps, radius_m, mu_surface,
              deflection_x_m, deflection_y_m, dt_s: float, damping_limit_nspm) -> TyreOutput:
    """Advance the carcass deflections by ``dt_s`` and return the tyre forces.

    Args:
      fz_n: normal load (zero when the wheel is off the ground).
      vx_mps, vy_mps: velocity of the contact patch in the tyre frame (forward, left).
      omega_radps: wheel spin, positive rolling forward.
      radius_m: effective rolling radius.
      mu_surface: surface friction scale under the patch (1 on track, less on grass).
      deflection_x_m, deflection_y_m: deflection states from the previous step.
      dt_s: step length.
      damping_limit_nspm: most longitudinal low-speed damping the wheel's spin integration can
        take explicitly (about its inertia / (radius^2 dt)).
    """
    sigma = model.relaxation_length_m
    speed = np.abs(vx_mps)
    slip_x = vx_mps - omega_radps * radius_m
    rate = speed / sigma
    ux = _relax(deflection_x_m, slip_x, rate, dt_s)
    uy = _relax(deflection_y_m, vy_mps, rate, dt_s)
    # a deflection beyond the sliding limit cannot be held: the carcass slips back to it
    limit = 1.5 * sigma
    ux = np.clip(ux, -limit, limit)
    uy = np.clip(uy, -limit, limit)
    kappa, alpha = ux / sigma, uy / sigma
    fx, fy = model.steady_forces(fz_n, kappa, alpha, mu_surface)
    low = np.clip(1.0 - speed / LOW_SPEED_MPS, 0.0, 1.0)
    kx, ky = model.slip_stiffness(fz_n, mu_surface)
    cx = np.minimum(kx / LOW_SPEED_MPS, damping_limit_nspm)
    cy = ky / LOW_SPEED_MPS
    # the damping may not exceed the friction available: it only stops what grip can stop
    cap_x = model.mu_x * model.friction(fz_n, mu_surface) * np.maximum(fz_n, 0.0)
    cap_y = model.mu_y * model.friction(fz_n, mu_surface) * np.maximum(fz_n, 0.0)
    fx = np.clip(fx - low * cx * slip_x, -cap_x, cap_x)
    fy = np.clip(fy - low * cy * vy_mps, -cap_y, cap_y)
    fx = fx - model.rolling_resistance * np.maximum(fz_n, 0.0) * np.tanh(
        vx_mps / ROLLING_RESISTANCE_SPEED_MPS)
    return TyreOutput(fx_n=fx, fy_n=fy, kappa=kappa, alpha=alpha, deflection_x_m=ux,
                      deflection_y_m=uy)
