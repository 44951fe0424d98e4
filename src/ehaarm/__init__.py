"""ehaarm: simulate, control, train and tune a two-joint arm driven by electro-hydraulic
actuators (neural adaptive backstepping with a prescribed performance constraint).

Importing the package changes no global JAX state; turn on 64-bit floats yourself
(``jax.config.update("jax_enable_x64", True)``) as the CLI and the tests do.
"""

from ._annc import NeuralModel as NeuralModel, annc as annc
from ._backstepping import (
    AbstractModelTerm as AbstractModelTerm,
    Backstepping as Backstepping,
    NominalModel as NominalModel,
    lyapunov_v3 as lyapunov_v3,
    tbc as tbc,
)
from ._closed_loop import (
    ENVELOPE as ENVELOPE,
    NONFINITE as NONFINITE,
    OK as OK,
    SOLVER as SOLVER,
    STATUS_NAMES as STATUS_NAMES,
    Rollout as Rollout,
    Signals as Signals,
    SolverOptions as SolverOptions,
    closed_loop_rhs as closed_loop_rhs,
    signals as signals,
    simulate as simulate,
)
from ._controller import AbstractController as AbstractController, ControlOutput as ControlOutput
from ._demand import SineDemand as SineDemand, demand_and_rate as demand_and_rate
from ._errors import EhaarmError as EhaarmError
from ._pid import PID as PID
from ._plant import (
    SCALABLE as SCALABLE,
    ActuatorParams as ActuatorParams,
    ArmParams as ArmParams,
    Plant as Plant,
    acceleration as acceleration,
    coriolis as coriolis,
    force_arm as force_arm,
    friction as friction,
    gravity as gravity,
    inertia as inertia,
    kinetic_energy as kinetic_energy,
    model_torque as model_torque,
    scale_plant as scale_plant,
    vector_field as vector_field,
)
from ._ppc import (
    PPC as PPC,
    envelope as envelope,
    envelope_margin as envelope_margin,
    r_gain as r_gain,
    rho as rho,
    transform as transform,
    transform_inv as transform_inv,
    transform_slope as transform_slope,
)
from ._rbf import RBFNet as RBFNet, default_net as default_net, halton_centres as halton_centres

__version__ = "0.1.0"
