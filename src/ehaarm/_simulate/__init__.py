"""Simulation: the closed loop on the adaptive path (diffrax) and on the fixed-step methods
(the sweep's fast loop), its status and signals, the scenarios, and one scenario run end to end.

The rest of the package imports the simulation from here, never from its modules."""

from ._closed_loop import ENVELOPE as ENVELOPE
from ._closed_loop import NONFINITE as NONFINITE
from ._closed_loop import OK as OK
from ._closed_loop import SOLVER as SOLVER
from ._closed_loop import STATUS_NAMES as STATUS_NAMES
from ._closed_loop import Rollout as Rollout
from ._closed_loop import Signals as Signals
from ._closed_loop import SolverOptions as SolverOptions
from ._closed_loop import Status as Status
from ._closed_loop import check_delay_horizon as check_delay_horizon
from ._closed_loop import closed_loop_rhs as closed_loop_rhs
from ._closed_loop import delay_periods as delay_periods
from ._closed_loop import signals as signals
from ._closed_loop import simulate as simulate
from ._closed_loop import whole_steps as whole_steps
from ._engines import ENGINES as ENGINES
from ._engines import check_engine as check_engine
from ._fixed_step import METHODS as METHODS
from ._fixed_step import METRIC_FIELDS as METRIC_FIELDS
from ._fixed_step import AbstractStageMethod as AbstractStageMethod
from ._fixed_step import ChebyshevRK as ChebyshevRK
from ._fixed_step import ClassicalRK as ClassicalRK
from ._fixed_step import FastSolver as FastSolver
from ._fixed_step import LowStorageRK as LowStorageRK
from ._fixed_step import batch_last as batch_last
from ._fixed_step import cast_floats as cast_floats
from ._fixed_step import check_pade_step as check_pade_step
from ._fixed_step import fast_rollout as fast_rollout
from ._fixed_step import fast_signals as fast_signals
from ._fixed_step import rkc_rows as rkc_rows
from ._fixed_step import stage_method as stage_method
from ._metrics import Metrics as Metrics
from ._metrics import metrics as metrics
from ._metrics import saturated as saturated
from ._run import RunResult as RunResult
from ._run import controller_params as controller_params
from ._run import format_run_summary as format_run_summary
from ._run import run as run
from ._run import summary_dict as summary_dict
from ._run import trajectory_arrays as trajectory_arrays
from ._scenarios import IV_C_FACTORS as IV_C_FACTORS
from ._scenarios import REAL_EFFECTS as REAL_EFFECTS
from ._scenarios import SCENARIOS as SCENARIOS
from ._scenarios import STEADY_FROM_S as STEADY_FROM_S
from ._scenarios import Scenario as Scenario
from ._scenarios import check_initial_state as check_initial_state
from ._scenarios import get_scenario as get_scenario
