"""The walls of a scene: bottom plate, top plate, the one-way fill membrane, and the rigid cylinder variant.

Heights come from the lattice of Eqs 7–10 for both envelope kinds, so a rigid-wall scene and a foil scene of
the same spec enclose the same column:

* bottom plate: z = z(row 2) − r_kf = 3 r_kf, normal +z, fixed. CHOICE: tangent to the bottom ring of foil
  spheres, so the granules rest on a floor level with the envelope's lower edge and no granule can slip
  below the bottom ring.
* top plate: z = z(row n_kfh−1) + r_kf, normal −z, driven. CHOICE: tangent to the top ring, the lid of the
  envelope. It lies at the membrane height, above which the loose granules wait during filling, so a backend
  must keep it inactive during the fill stage and remove the granules left above the membrane when filling
  ends (those are the ones that did not fit).
* fill membrane: the same plane, normal −z, fixed. One-way: it acts only on granules that have passed below
  it (pushing them down), so granules fall in and cannot climb back out.
* rigid variant (``geometry.envelope == 'rigid'``): a CylinderWall of radius s_r instead of the foil net.

Wall materials (Yade uses the sphere radius on both sides of a wall contact): the plates and the cylinder
take the granules' Young modulus and Poisson ratio; the plates the granules' friction angle, the cylinder
the foil's (it stands in for the foil), the membrane is frictionless (a numerical device, it must not drag).
"""

from __future__ import annotations

import numpy as np

from vppsim.scene.envelope import LatticeDimensions
from vppsim.scene.scene import CylinderWall, Motion, PlaneWall, WallKind
from vppsim.spec.study import StudySpec

UP = np.array([0.0, 0.0, 1.0])


def bottom_plate_height(dimensions: LatticeDimensions) -> float:
    """z of the bottom plate [m]: the bottom ring's z minus r_kf."""
    return float(dimensions.row_height(dimensions.bottom_row)) - dimensions.sphere_radius


def top_plate_height(dimensions: LatticeDimensions) -> float:
    """z of the top plate and the fill membrane [m]: the top ring's z plus r_kf."""
    return float(dimensions.row_height(dimensions.top_row)) + dimensions.sphere_radius


def build_planes(spec: StudySpec, dimensions: LatticeDimensions, with_membrane: bool) -> list[PlaneWall]:
    """Bottom plate, top plate and (when ``with_membrane``, i.e. there are granules to fill) the fill membrane."""
    granules = spec.granules

    def plane(kind: WallKind, height: float, normal: np.ndarray, motion: Motion, friction_angle: float) -> PlaneWall:
        return PlaneWall(
            kind=kind,
            point=np.array([0.0, 0.0, height]),
            normal=normal.copy(),
            motion=motion,
            young_modulus=granules.young_modulus,
            poisson_ratio=granules.poisson_ratio,
            friction_angle=friction_angle,
        )

    top = top_plate_height(dimensions)
    planes = [
        plane(WallKind.BOTTOM_PLATE, bottom_plate_height(dimensions), UP, Motion.FIXED, granules.friction_angle),
        plane(WallKind.TOP_PLATE, top, -UP, Motion.DRIVEN, granules.friction_angle),
    ]
    if with_membrane:
        planes.append(plane(WallKind.FILL_MEMBRANE, top, -UP, Motion.FIXED, 0.0))
    return planes


def build_cylinder(spec: StudySpec) -> CylinderWall | None:
    """The rigid cylinder wall of radius s_r for ``envelope: rigid``; None for the foil envelope."""
    if spec.geometry.envelope != "rigid":
        return None
    return CylinderWall(
        radius=spec.geometry.envelope_radius,
        young_modulus=spec.granules.young_modulus,
        poisson_ratio=spec.granules.poisson_ratio,
        friction_angle=spec.foil.friction_angle,
    )
