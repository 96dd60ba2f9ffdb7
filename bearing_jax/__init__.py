"""bearing_jax: a differentiable JAX simulator of faulty rolling-element bearings.

Importing it changes no JAX setting. `simulate`, `sweep`, `diagnose` and `identify` compute
in float64 by default, inside a scoped `jax.enable_x64` where the caller's x64 flag is off
(see `bearing_jax._precision`); pass `dtype=jnp.float32` to `simulate` for float32.
"""

from .contact import hertz_constant as hertz_constant
from .contact import hertz_force as hertz_force
from .contact import smooth_max0 as smooth_max0
from .defects import DEFECT_TYPES as DEFECT_TYPES
from .defects import FAULTS as FAULTS
from .defects import AbstractDefect as AbstractDefect
from .defects import BallDefect as BallDefect
from .defects import BallWander as BallWander
from .defects import InnerRaceDefect as InnerRaceDefect
from .defects import NoDefect as NoDefect
from .defects import OuterRaceDefect as OuterRaceDefect
from .defects import defect_type as defect_type
from .defects import max_drop as max_drop
from .diagnose import Diagnosis as Diagnosis
from .diagnose import diagnose as diagnose
from .geometry import BEARINGS as BEARINGS
from .geometry import BearingGeometry as BearingGeometry
from .geometry import FaultFrequencies as FaultFrequencies
from .geometry import bearing as bearing
from .geometry import fault_frequencies as fault_frequencies
from .geometry import geometry_from_dimensions as geometry_from_dimensions
from .geometry import load_bearing_file as load_bearing_file
from .model import BearingModel as BearingModel
from .model import vector_field as vector_field
from .noise import add_sensor_noise as add_sensor_noise
from .parameters import ModelParameters as ModelParameters
from .parameters import Resonator as Resonator
from .parameters import Slip as Slip
from .simulate import Simulation as Simulation
from .simulate import SimulationError as SimulationError
from .simulate import simulate as simulate
from .solver import RK4 as RK4
from .solver import AbstractSolver as AbstractSolver
from .solver import Diffrax as Diffrax
from .sweep import SweepResult as SweepResult
from .sweep import SweepStoreError as SweepStoreError
from .sweep import SweepStoreWarning as SweepStoreWarning
from .sweep import load_sweep as load_sweep
from .sweep import sweep as sweep

__version__ = "0.1.0"
