"""ehaarm: simulate, control, train and tune a two-joint arm driven by electro-hydraulic
actuators (neural adaptive backstepping with a prescribed performance constraint).

Importing the package changes no global JAX state; turn on 64-bit floats yourself
(``jax.config.update("jax_enable_x64", True)``) as the CLI and the tests do.
"""

# the public submodules, as attributes of the package (``ehaarm.sweep.run_sweep``)
from . import sweep as sweep  # noqa: E402
from . import tune as tune  # noqa: E402
from ._control._annc import NeuralModel as NeuralModel
from ._control._annc import annc as annc
from ._control._backstepping import AbstractModelTerm as AbstractModelTerm
from ._control._backstepping import Backstepping as Backstepping
from ._control._backstepping import NominalModel as NominalModel
from ._control._backstepping import lyapunov_v3 as lyapunov_v3
from ._control._backstepping import tbc as tbc
from ._control._controller import AbstractController as AbstractController
from ._control._controller import ControlOutput as ControlOutput
from ._control._demand import SineDemand as SineDemand
from ._control._demand import demand_and_rate as demand_and_rate
from ._control._gains import bench_gains as bench_gains
from ._control._gains import get_gains as get_gains
from ._control._gains import set_gains as set_gains
from ._control._pid import PID as PID
from ._control._ppc import PPC as PPC
from ._control._ppc import envelope as envelope
from ._control._ppc import envelope_margin as envelope_margin
from ._control._ppc import r_gain as r_gain
from ._control._ppc import rho as rho
from ._control._ppc import transform as transform
from ._control._ppc import transform_inv as transform_inv
from ._control._ppc import transform_slope as transform_slope
from ._control._rbf import RBFNet as RBFNet
from ._control._rbf import default_net as default_net
from ._control._rbf import halton_centres as halton_centres
from ._errors import EhaarmError as EhaarmError
from ._errors import EhaarmFault as EhaarmFault
from ._errors import SpecError as SpecError
from ._errors import check_input_file as check_input_file
from ._errors import check_seed as check_seed
from ._errors import parse_float as parse_float
from ._errors import parse_int as parse_int
from ._errors import read_json as read_json
from ._io import MANIFEST as MANIFEST
from ._io import OutputFolder as OutputFolder
from ._io import check_writable as check_writable
from ._io import json_default as json_default
from ._io import json_text as json_text
from ._io import load_trajectory as load_trajectory
from ._io import load_weights as load_weights
from ._io import save_trajectory as save_trajectory
from ._io import save_weights as save_weights
from ._io import strict_json as strict_json
from ._io import trajectory_bytes as trajectory_bytes
from ._io import weights_bytes as weights_bytes
from ._io import write_all as write_all
from ._model import SCALABLE as SCALABLE
from ._model import ActuatorParams as ActuatorParams
from ._model import ArmParams as ArmParams
from ._model import EndStops as EndStops
from ._model import Hydraulics as Hydraulics
from ._model import Plant as Plant
from ._model import Sensors as Sensors
from ._model import Valve as Valve
from ._model import acceleration as acceleration
from ._model import check_scale as check_scale
from ._model import contact_torque as contact_torque
from ._model import coriolis as coriolis
from ._model import cylinder_length as cylinder_length
from ._model import deliverable_speed as deliverable_speed
from ._model import force_arm as force_arm
from ._model import friction as friction
from ._model import gravity as gravity
from ._model import inertia as inertia
from ._model import kinetic_energy as kinetic_energy
from ._model import model_torque as model_torque
from ._model import scale_plant as scale_plant
from ._model import stroke_position as stroke_position
from ._model import valve_linearisation as valve_linearisation
from ._model import vector_field as vector_field
from ._plots import FIGURE_FORMATS as FIGURE_FORMATS
from ._plots import figure_bytes as figure_bytes
from ._plots import plot_estimates as plot_estimates
from ._plots import plot_tracking as plot_tracking
from ._plots import save_figure as save_figure
from ._registry import CONTROLLERS as CONTROLLERS
from ._registry import check_controller_name as check_controller_name
from ._registry import load_annc as load_annc
from ._registry import make_controller as make_controller
from ._registry import w0_source as w0_source
from ._simulate import ENGINES as ENGINES
from ._simulate import ENVELOPE as ENVELOPE
from ._simulate import NONFINITE as NONFINITE
from ._simulate import OK as OK
from ._simulate import PLANT_OPTIONS as PLANT_OPTIONS
from ._simulate import SCENARIOS as SCENARIOS
from ._simulate import SOLVER as SOLVER
from ._simulate import STATUS_NAMES as STATUS_NAMES
from ._simulate import Metrics as Metrics
from ._simulate import Rollout as Rollout
from ._simulate import RunResult as RunResult
from ._simulate import RunSpec as RunSpec
from ._simulate import Scenario as Scenario
from ._simulate import Signals as Signals
from ._simulate import SolverOptions as SolverOptions
from ._simulate import Status as Status
from ._simulate import check_annc_only as check_annc_only
from ._simulate import check_engine as check_engine
from ._simulate import check_initial_state as check_initial_state
from ._simulate import closed_loop_rhs as closed_loop_rhs
from ._simulate import format_run_summary as format_run_summary
from ._simulate import get_scenario as get_scenario
from ._simulate import metrics as metrics
from ._simulate import run as run_scenario  # noqa: F401  (public name)
from ._simulate import signals as signals
from ._simulate import simulate as simulate
from ._simulate import summary_dict as summary_dict
from ._simulate import trajectory_arrays as trajectory_arrays
from ._studies._paper._readings import readings_study as readings_study
from ._studies._paper._reproduce import reproduce as reproduce
from ._studies._pretraining._pretrain import DataConfig as DataConfig
from ._studies._pretraining._pretrain import incremental_design as incremental_design
from ._studies._pretraining._pretrain import plot_training as plot_training
from ._studies._pretraining._pretrain import pretrain as pretrain
from ._studies._pretraining._pretrain import pretrain_incremental as pretrain_incremental
from ._studies._robustness import falsify as falsify
from ._units import BAR as BAR
from ._units import DEG as DEG
from ._units import MM as MM
from ._version import __version__ as __version__

__all__ = [
    # the public submodules
    "sweep",
    "tune",
    # the model (eqs. 1-8)
    "SCALABLE",
    "ActuatorParams",
    "ArmParams",
    "EndStops",
    "Hydraulics",
    "Plant",
    "Sensors",
    "Valve",
    "acceleration",
    "contact_torque",
    "coriolis",
    "cylinder_length",
    "force_arm",
    "friction",
    "gravity",
    "inertia",
    "kinetic_energy",
    "model_torque",
    "scale_plant",
    "vector_field",
    "stroke_position",
    "deliverable_speed",
    "valve_linearisation",
    "check_scale",
    # units: multiply a value in the unit by its factor to get SI
    "DEG",
    "BAR",
    "MM",
    # the controllers (eqs. 9-30) and their gains
    "AbstractController",
    "ControlOutput",
    "PPC",
    "envelope",
    "envelope_margin",
    "r_gain",
    "rho",
    "transform",
    "transform_inv",
    "transform_slope",
    "PID",
    "AbstractModelTerm",
    "Backstepping",
    "NominalModel",
    "lyapunov_v3",
    "tbc",
    "NeuralModel",
    "annc",
    "RBFNet",
    "default_net",
    "halton_centres",
    "SineDemand",
    "demand_and_rate",
    "get_gains",
    "bench_gains",
    "set_gains",
    "load_annc",
    "CONTROLLERS",
    "check_controller_name",
    "make_controller",
    "w0_source",
    # the simulation
    "ENVELOPE",
    "NONFINITE",
    "OK",
    "SOLVER",
    "STATUS_NAMES",
    "Status",
    "Rollout",
    "Signals",
    "SolverOptions",
    "closed_loop_rhs",
    "signals",
    "simulate",
    "Metrics",
    "metrics",
    "SCENARIOS",
    "Scenario",
    "get_scenario",
    "check_initial_state",
    "ENGINES",
    "check_engine",
    "check_annc_only",
    "RunResult",
    "run_scenario",
    "falsify",
    "RunSpec",
    "PLANT_OPTIONS",
    "SpecError",
    "trajectory_arrays",
    "summary_dict",
    "format_run_summary",
    # the paper's study end to end
    "reproduce",
    "readings_study",
    # files, figures, errors
    "load_trajectory",
    "load_weights",
    "save_trajectory",
    "save_weights",
    "trajectory_bytes",
    "weights_bytes",
    "write_all",
    "OutputFolder",
    "check_writable",
    "MANIFEST",
    "read_json",
    "check_seed",
    "strict_json",
    "json_text",
    "json_default",
    "plot_tracking",
    "save_figure",
    "plot_estimates",
    "figure_bytes",
    "FIGURE_FORMATS",
    "EhaarmError",
    "EhaarmFault",
    "check_input_file",
    "parse_float",
    "parse_int",
    # pretraining W(0)
    "incremental_design",
    "pretrain_incremental",
    "pretrain",
    "DataConfig",
    "plot_training",
]
