"""bearing_jax: a differentiable JAX simulator of faulty rolling-element bearings.

Importing it turns on JAX's float64 mode: the solver's default accuracy needs it. Pass
`dtype=jnp.float32` to `simulate` for the float32 mode.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .contact import hertz_constant as hertz_constant
from .contact import hertz_force as hertz_force
from .contact import smooth_max0 as smooth_max0
from .defects import DEFECT_TYPES as DEFECT_TYPES
from .defects import FAULTS as FAULTS
from .defects import AbstractDefect as AbstractDefect
from .defects import BallDefect as BallDefect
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
from .model import BearingModel as BearingModel
from .model import ModelParameters as ModelParameters
from .model import Resonator as Resonator
from .model import Slip as Slip
from .model import vector_field as vector_field
from .noise import add_sensor_noise as add_sensor_noise
from .simulate import Simulation as Simulation
from .simulate import SimulationError as SimulationError
from .simulate import simulate as simulate
from .simulate import simulate_batch as simulate_batch
from .sweep import SweepResult as SweepResult
from .sweep import load_sweep as load_sweep
from .sweep import sweep as sweep

__version__ = "0.1.0"
