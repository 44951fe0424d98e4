"""ehaarm: simulate, control, train and tune a two-joint arm driven by electro-hydraulic
actuators (neural adaptive backstepping with a prescribed performance constraint).

Importing the package changes no global JAX state; turn on 64-bit floats yourself
(``jax.config.update("jax_enable_x64", True)``) as the CLI and the tests do.
"""

from ._annc import NeuralModel as NeuralModel
from ._annc import annc as annc
from ._backstepping import AbstractModelTerm as AbstractModelTerm
from ._backstepping import Backstepping as Backstepping
from ._backstepping import NominalModel as NominalModel
from ._backstepping import lyapunov_v3 as lyapunov_v3
from ._backstepping import tbc as tbc
from ._closed_loop import ENVELOPE as ENVELOPE
from ._closed_loop import NONFINITE as NONFINITE
from ._closed_loop import OK as OK
from ._closed_loop import SOLVER as SOLVER
from ._closed_loop import STATUS_NAMES as STATUS_NAMES
from ._closed_loop import Rollout as Rollout
from ._closed_loop import Signals as Signals
from ._closed_loop import SolverOptions as SolverOptions
from ._closed_loop import closed_loop_rhs as closed_loop_rhs
from ._closed_loop import signals as signals
from ._closed_loop import simulate as simulate
from ._controller import AbstractController as AbstractController
from ._controller import ControlOutput as ControlOutput
from ._demand import SineDemand as SineDemand
from ._demand import demand_and_rate as demand_and_rate
from ._errors import EhaarmError as EhaarmError
from ._io import load_trajectory as load_trajectory
from ._io import load_weights as load_weights
from ._io import save_trajectory as save_trajectory
from ._io import save_weights as save_weights
from ._metrics import Metrics as Metrics
from ._metrics import metrics as metrics
from ._pid import PID as PID
from ._plant import SCALABLE as SCALABLE
from ._plant import ActuatorParams as ActuatorParams
from ._plant import ArmParams as ArmParams
from ._plant import EndStops as EndStops
from ._plant import Plant as Plant
from ._plant import acceleration as acceleration
from ._plant import contact_torque as contact_torque
from ._plant import coriolis as coriolis
from ._plant import cylinder_length as cylinder_length
from ._plant import force_arm as force_arm
from ._plant import friction as friction
from ._plant import gravity as gravity
from ._plant import inertia as inertia
from ._plant import kinetic_energy as kinetic_energy
from ._plant import model_torque as model_torque
from ._plant import scale_plant as scale_plant
from ._plant import vector_field as vector_field
from ._ppc import PPC as PPC
from ._ppc import envelope as envelope
from ._ppc import envelope_margin as envelope_margin
from ._ppc import r_gain as r_gain
from ._ppc import rho as rho
from ._ppc import transform as transform
from ._ppc import transform_inv as transform_inv
from ._ppc import transform_slope as transform_slope
from ._pretrain import incremental_design as incremental_design
from ._pretrain import pretrain_incremental as pretrain_incremental
from ._rbf import RBFNet as RBFNet
from ._rbf import default_net as default_net
from ._rbf import halton_centres as halton_centres
from ._run import load_annc as load_annc
from ._scenarios import SCENARIOS as SCENARIOS
from ._scenarios import Scenario as Scenario
from ._scenarios import get_scenario as get_scenario

__version__ = "0.1.0"
