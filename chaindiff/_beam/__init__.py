"""The curved-beam element's model: its geometry, the rod and its equilibrium path,
its shapes, materials and files to print (docs/beams.md). The law built on it is
`_laws._curved_beam.CurvedBeam`."""

from ._geometry import BeamGeometry, discretise
from ._materials import MATERIALS, Material, material
from ._path import BeamCurve, beam_curve

__all__ = [
    "MATERIALS",
    "BeamCurve",
    "BeamGeometry",
    "Material",
    "beam_curve",
    "discretise",
    "material",
]
