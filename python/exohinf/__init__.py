"""exohinf — real-time nonlinear H∞ control for a 2-DOF hip/knee exoskeleton.

The numerics run in a no-alloc Rust core (``exohinf._exohinf``); :mod:`exohinf.reference` is an
independent NumPy implementation of the same equations, used as the oracle of the tests.
State x = [θ1, θ̇1, θ2, θ̇2] (rad, rad/s), input u = [τ1, τ2] (N·m).
"""

from exohinf import _cpu

_cpu.check()  # before the compiled core is loaded (see exohinf/_cpu.py)

from exohinf._errors import (
    ExohinfError,
    InputError,
    LifecycleError,
    ParameterError,
    RiccatiError,
    SampledDataWarning,
)
from exohinf._exohinf import Exoskeleton, ExoParams
from exohinf._exohinf import (
    Disturbance,
    HinfKalmanFilter,
    LinearHinfFilter,
    PdGravityController,
    Reference,
)
from exohinf._exohinf import (
    RiccatiReport,
    care,
    hinf_care,
    hinf_care_report,
    rho_min,
    rho_min_bracket,
)
from exohinf._exohinf import (
    BaselineController,
    ComputedTorqueController,
    HinfController,
    SlidingModeController,
)
from exohinf._exohinf import Fault, SafeController, SafetySettings
from exohinf._exohinf import ExoController
from exohinf._exohinf import LqrController, PythonController, plant_step
from exohinf.sim import SimResult, simulate
from exohinf.batch import BatchResult, Job, map_on_dask, simulate_batch

__all__ = [
    "ExoParams",
    "Exoskeleton",
    "ExohinfError",
    "InputError",
    "LifecycleError",
    "ParameterError",
    "RiccatiError",
    "SampledDataWarning",
    "BaselineController",
    "ComputedTorqueController",
    "HinfController",
    "SlidingModeController",
    "Disturbance",
    "HinfKalmanFilter",
    "LinearHinfFilter",
    "PdGravityController",
    "Reference",
    "SimResult",
    "simulate",
    "LqrController",
    "PythonController",
    "plant_step",
    "BatchResult",
    "Job",
    "map_on_dask",
    "simulate_batch",
    "Fault",
    "SafeController",
    "SafetySettings",
    "ExoController",
    "RiccatiReport",
    "care",
    "hinf_care",
    "hinf_care_report",
    "rho_min",
    "rho_min_bracket",
]
