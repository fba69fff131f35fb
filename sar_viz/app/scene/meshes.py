"""Robot meshes built with trimesh, in the robot's body frame (x forward, z up, metres).

The biped's origin is its centre of mass (the LIP's CoM, `com_height_m` above the ground), so the
mesh can be placed directly at `RobotState.position_m`. The quadrotor's origin is its body centre.
Both are built once per robot and sent as GLB; afterwards only their pose changes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
import viser.transforms as tf

from sar_viz.config import Scenario

RGB = tuple[int, int, int]


def _paint(mesh: trimesh.Trimesh, color: RGB) -> trimesh.Trimesh:
    # trimesh.creation's meshes carry ColorVisuals (the Trimesh.visual property is typed as any
    # visual, or None)
    assert isinstance(mesh.visual, trimesh.visual.ColorVisuals)
    mesh.visual.face_colors = np.array([*color, 255], dtype=np.uint8)
    return mesh


def _join(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One mesh of all the parts (`trimesh.util.concatenate` is typed as returning any Geometry;
    of meshes it makes a mesh)."""
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def _box(extents_m: tuple[float, float, float], center_m: tuple[float, float, float],
         color: RGB) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents_m)
    box.apply_translation(center_m)
    return _paint(box, color)


def biped_mesh(com_height_m: float = 1.02, color: RGB = (235, 140, 40)) -> trimesh.Trimesh:
    """A recognisable biped: torso, two legs reaching the ground, a head, a small forward nose.

    Proportions follow Digit loosely (hip at the CoM, legs `com_height_m` long).
    """
    dark = (60, 60, 70)
    leg_r_m = 0.05
    hip_half_width_m = 0.13
    parts = []
    for side in (-1.0, 1.0):
        leg = trimesh.creation.cylinder(radius=leg_r_m, height=com_height_m, sections=12)
        # Cylinder is centred on the origin along z: shift so it spans ground .. hip.
        leg.apply_translation((0.0, side * hip_half_width_m, -com_height_m / 2.0))
        parts.append(_paint(leg, dark))
        parts.append(_box((0.22, 0.09, 0.04), (0.05, side * hip_half_width_m,
                                               -com_height_m + 0.02), dark))
    parts.append(_box((0.22, 0.38, 0.5), (0.0, 0.0, 0.27), color))
    head = trimesh.creation.icosphere(subdivisions=2, radius=0.11)
    head.apply_translation((0.0, 0.0, 0.65))
    parts.append(_paint(head, color))
    # A "visor" on the front of the head so the heading is visible.
    parts.append(_box((0.04, 0.16, 0.06), (0.1, 0.0, 0.66), dark))
    return _join(parts)


def quadrotor_mesh(arm_length_m: float = 0.35, color: RGB = (40, 120, 230)) -> trimesh.Trimesh:
    """A quadrotor: central body, four arms in an X, four rotor discs at the arm tips.

    The front two rotors are red so the direction of travel is visible.
    """
    dark = (50, 50, 55)
    parts = [_box((0.22, 0.16, 0.08), (0.0, 0.0, 0.0), color)]
    for k in range(4):
        angle = np.pi / 4.0 + k * np.pi / 2.0
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        arm = trimesh.creation.box(extents=(arm_length_m, 0.035, 0.03))
        rotation = tf.SE3.from_rotation(tf.SO3.from_z_radians(angle)).as_matrix()
        arm.apply_transform(rotation)
        arm.apply_translation(direction * arm_length_m / 2.0)
        parts.append(_paint(arm, dark))
        rotor = trimesh.creation.cylinder(radius=0.14, height=0.015, sections=20)
        rotor.apply_translation(direction * arm_length_m + np.array([0.0, 0.0, 0.04]))
        front = direction[0] > 0.0
        parts.append(_paint(rotor, (220, 60, 50) if front else (170, 170, 175)))
    return _join(parts)


MESHES: dict[str, Callable[[Scenario], trimesh.Trimesh]] = {
    "digit": lambda s: biped_mesh(s.biped.com_height_m),
    "quadrotor": lambda s: quadrotor_mesh(),
}
"""Mesh builders by name (`KindProfile.mesh`)."""


def mesh_for(name: str, scenario: Scenario) -> trimesh.Trimesh:
    """The mesh named by a kind's profile (`KindProfile.mesh`), sized for the scenario."""
    try:
        return MESHES[name](scenario)
    except KeyError:
        raise ValueError(f"no mesh named {name!r} (known: {', '.join(MESHES)})") from None
