"""The vehicle as a MuJoCo body tree (MjSpec): free chassis, four sprung corners, steered and spun wheels.

The model carries mass, inertia, joints and contact geometry only. Springs, dampers, anti-roll
bars, bump stops, tyre forces, drive and brake torques are computed from the state by the
vehicle's force functions and applied each step, so the same maths runs for one car or a batch.
The wheel collision cylinders meet the terrain with frictionless (normal-only) contacts: MuJoCo
carries the car's weight, the tyre model provides every force in the road plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vehicles.params import VehicleParams

GRAVITY_MPS2 = 9.81
CORNERS = ("fl", "fr", "rl", "rr")
# The tyre's vertical compliance is MuJoCo's soft contact, with the time constant of the wheel's
# hop on the tyre: sqrt(unsprung mass / radial stiffness), about 13 ms (above two time steps).
# MuJoCo's contact holds the corner with only about a millimetre of penetration, so the wheels are
# placed a full radius above the ground and the car rests at its centre-of-gravity height.
CONTACT_DAMPRATIO = 0.7
# Hard travel limits, a backstop a little beyond the modelled bump stops.
HARD_LIMIT_MARGIN_M = 0.06
STEER_KP_NMPRAD = 20000.0
STEER_ARMATURE_KGM2 = 1.0


@dataclass(frozen=True)
class VehicleLayout:
    """Where the vehicle's parts sit and what holds it up at rest.

    Attributes:
      name: prefix of every element of this vehicle in the model.
      cg_to_front_m: distance from the centre of gravity forward to the front axle.
      cg_to_rear_m: distance from the centre of gravity back to the rear axle.
      corner_xy_m: [4, 2] wheel-centre x (forward) and y (left) in the chassis frame, FL FR RL RR.
      wheel_radius_m: [4] unloaded tyre radius.
      unsprung_mass_kg: [4] mass of each corner below the spring.
      static_spring_load_n: [4] spring force at each corner at rest on level ground (ride height).
      wheel_centre_z_m: [4] wheel-centre height in the chassis frame at ride height.
      ride_height_m: height of the chassis frame (the centre of gravity) over flat ground at rest.
      total_mass_kg: mass of the whole car.
    """

    name: str
    cg_to_front_m: float
    cg_to_rear_m: float
    corner_xy_m: np.ndarray
    wheel_radius_m: np.ndarray
    unsprung_mass_kg: np.ndarray
    static_spring_load_n: np.ndarray
    wheel_centre_z_m: np.ndarray
    ride_height_m: float
    total_mass_kg: float

    def element(self, kind: str, corner: str | None = None) -> str:
        """Name of an element: ``element("wheel", "fl")`` is ``car/wheel_fl``."""
        return f"{self.name}/{kind}" + (f"_{corner}" if corner else "")


def vehicle_layout(params: VehicleParams, name: str = "car") -> VehicleLayout:
    c, t, s = params.chassis, params.tyres, params.suspension
    a = c.wheelbase_m * (1.0 - c.front_weight_fraction)
    b = c.wheelbase_m * c.front_weight_fraction
    radius = np.array([t.radius_front_m] * 2 + [t.radius_rear_m] * 2)
    unsprung = np.array([s.unsprung_mass_front_kg] * 2 + [s.unsprung_mass_rear_kg] * 2)
    axle_load = c.mass_kg * GRAVITY_MPS2 * np.array(
        [c.front_weight_fraction] * 2 + [1.0 - c.front_weight_fraction] * 2) / 2.0
    return VehicleLayout(
        name=name, cg_to_front_m=a, cg_to_rear_m=b,
        corner_xy_m=np.array([[a, c.track_front_m / 2], [a, -c.track_front_m / 2],
                              [-b, c.track_rear_m / 2], [-b, -c.track_rear_m / 2]]),
        wheel_radius_m=radius, unsprung_mass_kg=unsprung,
        static_spring_load_n=axle_load - unsprung * GRAVITY_MPS2,
        wheel_centre_z_m=radius - c.cg_height_m,
        ride_height_m=c.cg_height_m, total_mass_kg=c.mass_kg)


def _sprung_properties(params: VehicleParams, layout: VehicleLayout):
    """Mass, centre of mass and principal inertia of the chassis once the corners are taken out."""
    c = params.chassis
    m_u = layout.unsprung_mass_kg
    m_s = c.mass_kg - m_u.sum()
    corner = np.column_stack([layout.corner_xy_m, layout.wheel_centre_z_m])
    com = -(m_u[:, None] * corner).sum(axis=0) / m_s  # the whole car's centre stays at the origin
    rel = corner - com
    parallel = np.array([(m_u * (rel[:, 1] ** 2 + rel[:, 2] ** 2)).sum(),
                         (m_u * (rel[:, 0] ** 2 + rel[:, 2] ** 2)).sum(),
                         (m_u * (rel[:, 0] ** 2 + rel[:, 1] ** 2)).sum()])
    whole = np.array([c.roll_inertia_kgm2, c.pitch_inertia_kgm2, c.yaw_inertia_kgm2])
    inertia = np.maximum(whole - parallel - m_s * np.array(
        [com[1] ** 2 + com[2] ** 2, com[0] ** 2 + com[2] ** 2, com[0] ** 2 + com[1] ** 2]),
        0.2 * whole)
    return m_s, com, inertia


def _coupe_body(body: mujoco.MjsBody, params: VehicleParams, rgba) -> None:
    """Visual shell of a front-engined coupe, composed of primitives (no collision)."""
    c = params.chassis
    half_l, half_w = c.length_m / 2, c.width_m / 2
    ground = -c.cg_height_m
    dark = [0.08, 0.09, 0.11, 1.0]

    def visual(kind, size, pos, colour, quat=None):
        g = body.add_geom()
        g.type, g.size, g.pos, g.rgba = kind, size, pos, colour
        if quat is not None:
            g.quat = quat
        g.contype = g.conaffinity = 0
        g.group = 1
        g.mass = 0.0
        g.density = 0.0

    box, ell = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_ELLIPSOID
    sill = ground + 0.16
    visual(box, [half_l * 0.86, half_w * 0.97, 0.17], [0.05, 0, sill + 0.17], rgba)
    visual(ell, [half_l * 0.98, half_w, 0.26], [0.0, 0, sill + 0.30], rgba)  # flanks and bumpers
    visual(ell, [0.95, half_w * 0.86, 0.18], [1.0, 0, sill + 0.48], rgba)  # long bonnet
    roof = c.height_m - 0.16 - 0.52  # roof crown at the car's published height
    visual(ell, [1.30, half_w * 0.78, 0.52], [-0.45, 0, sill + roof], rgba)  # fastback roof
    visual(ell, [1.12, half_w * 0.745, 0.47], [-0.40, 0, sill + roof + 0.04], dark)  # glasshouse
    visual(box, [0.02, half_w * 0.35, 0.09], [half_l - 0.02, 0, sill + 0.22], dark)  # spindle grille
    for side in (1, -1):
        visual(box, [0.10, 0.18, 0.03], [half_l - 0.25, side * (half_w - 0.28), sill + 0.42],
               [0.9, 0.9, 0.95, 1.0])  # headlights
        visual(box, [0.03, 0.30, 0.03], [-half_l + 0.06, side * (half_w - 0.35), sill + 0.40],
               [0.8, 0.05, 0.05, 1.0])  # tail lights


def add_vehicle(spec: mujoco.MjSpec, params: VehicleParams, pos_m=(0.0, 0.0, 0.0), yaw_rad=0.0,
                name: str = "car", rgba=(0.72, 0.06, 0.08, 1.0)) -> VehicleLayout:
    """Add a vehicle to ``spec``'s world, its centre of gravity at ``pos_m``, heading ``yaw_rad``."""
    if spec.compiler.degree:
        raise ValueError("add_vehicle needs a spec with compiler.degree = False (radians)")
    layout = vehicle_layout(params, name)
    t = params.tyres
    m_s, com, inertia = _sprung_properties(params, layout)

    chassis = spec.worldbody.add_body()
    chassis.name = layout.element("chassis")
    chassis.pos = list(pos_m)
    chassis.quat = [np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)]
    chassis.mass = m_s
    chassis.ipos = com.tolist()
    chassis.inertia = inertia.tolist()
    chassis.explicitinertial = True
    free = chassis.add_freejoint()
    free.name = layout.element("free")
    _coupe_body(chassis, params, list(rgba))

    travel = params.suspension.travel_m + HARD_LIMIT_MARGIN_M
    for k, corner in enumerate(CORNERS):
        front = k < 2
        radius = layout.wheel_radius_m[k]
        width = t.width_front_m if front else t.width_rear_m
        upright = chassis.add_body()
        upright.name = layout.element("upright", corner)
        upright.pos = [*layout.corner_xy_m[k], layout.wheel_centre_z_m[k]]
        upright.mass = 0.4 * layout.unsprung_mass_kg[k]
        upright.ipos = [0.0, 0.0, 0.0]
        upright.inertia = [0.3, 0.3, 0.3]
        upright.explicitinertial = True
        slide = upright.add_joint()
        slide.name = layout.element("suspension", corner)
        slide.type = mujoco.mjtJoint.mjJNT_SLIDE
        slide.axis = [0.0, 0.0, 1.0]
        slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        slide.range = [-travel, travel]
        if front:
            steer = upright.add_joint()
            steer.name = layout.element("steer", corner)
            steer.type = mujoco.mjtJoint.mjJNT_HINGE
            steer.axis = [0.0, 0.0, 1.0]
            steer.armature = STEER_ARMATURE_KGM2
            steer.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            lock = 1.4 * params.steering.max_angle_rad
            steer.range = [-lock, lock]
            act = spec.add_actuator()
            act.name = layout.element("steer", corner)
            act.target = steer.name
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_position(kp=STEER_KP_NMPRAD, kv=2.0 * np.sqrt(STEER_KP_NMPRAD * 1.5))
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-lock, lock]

        wheel = upright.add_body()
        wheel.name = layout.element("wheel", corner)
        wheel.mass = 0.6 * layout.unsprung_mass_kg[k]
        wheel.ipos = [0.0, 0.0, 0.0]
        wheel.inertia = [0.6 * t.wheel_inertia_kgm2, t.wheel_inertia_kgm2,
                         0.6 * t.wheel_inertia_kgm2]
        wheel.explicitinertial = True
        spin = wheel.add_joint()
        spin.name = layout.element("spin", corner)
        spin.type = mujoco.mjtJoint.mjJNT_HINGE
        spin.axis = [0.0, 1.0, 0.0]
        # the brakes are this joint's dry friction; a near-hard friction constraint keeps a held
        # wheel from creeping under the soft default
        spin.solimp_friction = [0.9999, 0.99999, 0.001, 0.5, 2.0]
        axle = [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]  # cylinder axis from z onto the axle (y)
        # The contact geometry is a sphere of the tyre's radius: under the wheel it meets the
        # ground where the tread would, its normal is the terrain's, and MuJoCo collides it with
        # a height field at about half the cost of a cylinder (measured, 64 cars: 8.7 against
        # 15.8 us per car step). The visible tyre is the cylinder below.
        tyre = wheel.add_geom()
        tyre.name = layout.element("tyre", corner)
        tyre.type = mujoco.mjtGeom.mjGEOM_SPHERE
        tyre.size = [radius, 0.0, 0.0]
        tyre.condim = 1  # normal force only: the tyre model owns friction
        tyre.priority = 1  # so the terrain's own contact dimension does not override it
        hop_s = float(np.sqrt(layout.unsprung_mass_kg[k] / t.vertical_stiffness_npm))
        tyre.solref = [hop_s, CONTACT_DAMPRATIO]
        tyre.group = 3
        tyre.mass = 0.0
        tyre.density = 0.0
        tread = wheel.add_geom()
        tread.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        tread.size, tread.quat, tread.rgba = [radius, width / 2, 0.0], axle, [0.05, 0.05, 0.05, 1.0]
        tread.contype = tread.conaffinity = 0
        tread.group, tread.mass, tread.density = 1, 0.0, 0.0
        rim = wheel.add_geom()
        rim.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        rim.size, rim.rgba, rim.quat = [radius * 0.62, width / 2 + 0.004, 0], [0.75, 0.75, 0.78, 1], axle
        rim.contype = rim.conaffinity = 0
        rim.group, rim.mass, rim.density = 1, 0.0, 0.0
        spoke = wheel.add_geom()  # shows the wheel turning
        spoke.type = mujoco.mjtGeom.mjGEOM_BOX
        spoke.size = [radius * 0.58, width / 2 + 0.008, 0.03]
        spoke.rgba = [0.2, 0.2, 0.22, 1]
        spoke.contype = spoke.conaffinity = 0
        spoke.group, spoke.mass, spoke.density = 1, 0.0, 0.0
    return layout
