"""Force laws of one bistable element, one module per kind, and what a chain and a
user do with them (docs/model.md, "Force laws"; docs/beams.md):

- `_base`: what every law shares (`AbstractLaw`, `Extrema`, phases);
- `_trilinear`, `_polynomial`, `_curved_beam`: the kinds (the beam's rod model is
  `chaindiff._beam`);
- `_stack`: a chain's laws as one batch (`LawStack`), which `Chain` calls downward;
- `_measured`, `_fit`, `_beam_fit`: laws from data and from other laws;
- `_summary`: a law in numbers (`chaindiff laws`).
"""

from ._base import NEVER, PHASE_LABELS, AbstractLaw, Extrema, phase_of
from ._beam_fit import BeamFit, fit_beam
from ._curved_beam import CurvedBeam, StrainWarning, beam_volume
from ._fit import FitReport, fit_force_curve, fit_polynomial, polynomial_with_extrema, trilinear_approximation
from ._measured import MeasuredDataError, loading_cycles, read_force_curve
from ._polynomial import Polynomial
from ._stack import LawStack
from ._summary import law_summary
from ._trilinear import Trilinear

__all__ = [
    "NEVER",
    "PHASE_LABELS",
    "AbstractLaw",
    "BeamFit",
    "CurvedBeam",
    "Extrema",
    "FitReport",
    "LawStack",
    "MeasuredDataError",
    "Polynomial",
    "StrainWarning",
    "Trilinear",
    "beam_volume",
    "fit_beam",
    "fit_force_curve",
    "fit_polynomial",
    "law_summary",
    "loading_cycles",
    "phase_of",
    "polynomial_with_extrema",
    "read_force_curve",
    "trilinear_approximation",
]
