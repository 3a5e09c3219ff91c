"""chaindiff: differentiable design of multistable chains driven by one input rate.

Units throughout: mm, N, s (damping N s/mm, stiffness N/mm, rates mm/s).
float64 is not switched on here; the caller does it with
`jax.config.update("jax_enable_x64", True)` before building a chain (chaindiff warns
once where it is off, `PrecisionWarning`). The compilation cache is on from the first
chain built (`CHAINDIFF_CACHE_DIR=off` keeps it off; `enable_compilation_cache`).
"""

from ._alone import Alone, alone_at, snaps_alone
from ._analytic import two_element_closed_form, two_element_linear
from ._atlas import Atlas, Cycle, atlas, distributed_atlas
from ._beam import MATERIALS, BeamCurve, BeamGeometry, Material, beam_curve
from ._beam._export import export_element
from ._beam._shape import beam_shape
from ._cache import enable_compilation_cache
from ._chain import Chain, Element
from ._critical import CriticalRates, Interval, critical_rate, critical_rates
from ._design import (
    Constraints,
    DesignError,
    DesignProblem,
    DesignResult,
    DesignSpec,
    DesignState,
    MonteCarlo,
    Robust,
    Target,
    design,
    monte_carlo,
    perturbed,
)
from ._design import run as design_run
from ._design import step as design_step
from ._direction import Direction
from ._drive import Leg, cycle, default_duration, default_schedule, drive
from ._equilibria import (
    Branch,
    Equilibrium,
    branches,
    equilibria,
    hessian_eigenvalues,
    is_stable,
    k_eq,
    plane_curves,
    stable_states,
)
from ._errors import ChainDiffError, InputError, LawError, SceneError, SolverError
from ._laws import (
    PHASE_LABELS,
    AbstractLaw,
    BeamFit,
    CurvedBeam,
    Extrema,
    FitReport,
    MeasuredDataError,
    Polynomial,
    StrainWarning,
    Trilinear,
    fit_beam,
    fit_force_curve,
    fit_polynomial,
    law_summary,
    loading_cycles,
    phase_of,
    polynomial_with_extrema,
    read_force_curve,
    trilinear_approximation,
)
from ._plan import Plan, PlanError, Stage, plan_cycle
from ._rest import RestEdge, plan_auto_cycle, plan_rest_cycle
from ._rest_atlas import DrawnCycle, RestAtlas, distributed_rest_atlas, rest_atlas
from ._results import RESULTS
from ._scene import Scene, load_scene, parse_scene, scene_dict, write_scene
from ._schedule import DEFAULT_MOTOR, Schedule, Segment
from ._session import PrecisionWarning
from ._sharding import initialize_distributed
from ._simulate import Simulation, Transition, simulate
from ._solver import ACCURACY, Solver
from ._stage import pair_margin
from ._start import Handoff, start_state, state_string
from ._sweep import Sweep, default_chunk, sweep
from ._workers import Workers

__all__ = [
    "Alone",
    "alone_at",
    "snaps_alone",
    "Constraints",
    "DesignError",
    "DesignResult",
    "DesignSpec",
    "DesignProblem",
    "DesignState",
    "enable_compilation_cache",
    "MonteCarlo",
    "Robust",
    "Target",
    "Workers",
    "design",
    "drive",
    "design_run",
    "design_step",
    "initialize_distributed",
    "monte_carlo",
    "perturbed",
    "ACCURACY",
    "RESULTS",
    "Direction",
    "Atlas",
    "Branch",
    "Cycle",
    "DEFAULT_MOTOR",
    "Equilibrium",
    "Handoff",
    "Plan",
    "PlanError",
    "Stage",
    "atlas",
    "distributed_atlas",
    "branches",
    "equilibria",
    "hessian_eigenvalues",
    "k_eq",
    "plan_cycle",
    "DrawnCycle",
    "RestAtlas",
    "RestEdge",
    "distributed_rest_atlas",
    "plan_rest_cycle",
    "plan_auto_cycle",
    "rest_atlas",
    "scene_dict",
    "stable_states",
    "write_scene",
    "AbstractLaw",
    "BeamCurve",
    "BeamFit",
    "MATERIALS",
    "Material",
    "StrainWarning",
    "beam_shape",
    "export_element",
    "fit_beam",
    "law_summary",
    "BeamGeometry",
    "Chain",
    "CurvedBeam",
    "beam_curve",
    "ChainDiffError",
    "CriticalRates",
    "Element",
    "Extrema",
    "InputError",
    "Interval",
    "LawError",
    "Leg",
    "PHASE_LABELS",
    "Polynomial",
    "PrecisionWarning",
    "Scene",
    "SceneError",
    "Schedule",
    "Segment",
    "Simulation",
    "Solver",
    "SolverError",
    "Sweep",
    "Transition",
    "Trilinear",
    "critical_rate",
    "critical_rates",
    "default_chunk",
    "cycle",
    "default_duration",
    "default_schedule",
    "fit_polynomial",
    "fit_force_curve",
    "FitReport",
    "loading_cycles",
    "MeasuredDataError",
    "read_force_curve",
    "is_stable",
    "load_scene",
    "pair_margin",
    "parse_scene",
    "phase_of",
    "plane_curves",
    "polynomial_with_extrema",
    "simulate",
    "start_state",
    "state_string",
    "sweep",
    "trilinear_approximation",
    "two_element_closed_form",
    "two_element_linear",
]

from ._provenance import VERSION as __version__  # noqa: E402, F401
