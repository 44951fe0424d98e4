"""Monte Carlo robustness sweeps: plants drawn with parametric uncertainty
(``_sampling``), one batched fixed-step closed loop per block of samples
(:func:`ehaarm.sweep.fast_rollout`), run on local devices or pinned worker processes
(``_runner``, ``_workers``; several hosts through :mod:`ehaarm._compute`), chunk files with
resume (``_store``), and a
summary with plots (``_summary``).

The simulated plant of sample i is the sweep's nominal plant times the sample's factors (a
scenario's own ``scales`` are not applied: the sweep's factors replace them). The scenario
supplies the demands, the initial state, the horizon and the saturation.
"""

from ..._compute import cpu_workers as cpu_workers
from ..._compute import init_distributed as init_distributed
from ..._compute import set_cpu_devices as set_cpu_devices
from ..._simulate import ENVELOPE as ENVELOPE
from ..._simulate import METHODS as METHODS
from ..._simulate import METRIC_FIELDS as METRIC_FIELDS
from ..._simulate import NONFINITE as NONFINITE
from ..._simulate import OK as OK
from ..._simulate import AbstractStageMethod as AbstractStageMethod
from ..._simulate import ChebyshevRK as ChebyshevRK
from ..._simulate import ClassicalRK as ClassicalRK
from ..._simulate import FastSolver as FastSolver
from ..._simulate import LowStorageRK as LowStorageRK
from ..._simulate import batch_last as batch_last
from ..._simulate import fast_rollout as fast_rollout
from ..._simulate import rkc_rows as rkc_rows
from ..._simulate import stage_method as stage_method
from ._config import SweepConfig as SweepConfig
from ._config import controller_digest as controller_digest
from ._degradation import Requirement as Requirement
from ._degradation import at_radius as at_radius
from ._degradation import degradation as degradation
from ._degradation import plot_degradation as plot_degradation
from ._degradation import run_degradation as run_degradation
from ._falsify import FALSIFY_FILES as FALSIFY_FILES
from ._falsify import FALSIFY_METHODS as FALSIFY_METHODS
from ._falsify import FalsifyResult as FalsifyResult
from ._falsify import falsify as falsify
from ._falsify import format_falsification as format_falsification
from ._falsify import plot_falsification as plot_falsification
from ._falsify import replay_worst as replay_worst
from ._falsify import run_falsification as run_falsification
from ._replay import Replay as Replay
from ._replay import config_from_folder as config_from_folder
from ._replay import replay_sample as replay_sample
from ._runner import BatchRunner as BatchRunner
from ._sampling import DEFAULT_RANGE as DEFAULT_RANGE
from ._sampling import DEFAULT_VARY as DEFAULT_VARY
from ._sampling import PAPER_CASE as PAPER_CASE
from ._sampling import VarySpec as VarySpec
from ._sampling import parse_vary as parse_vary
from ._sampling import perturbed_plant as perturbed_plant
from ._sampling import sample_factors as sample_factors
from ._stats import clopper_pearson as clopper_pearson
from ._stats import hoeffding_samples as hoeffding_samples
from ._store import load_results as load_results
from ._store import run_sweep as run_sweep
from ._summary import failure_maps as failure_maps
from ._summary import format_summary as format_summary
from ._summary import plot_distributions as plot_distributions
from ._summary import plot_drivers as plot_drivers
from ._summary import plot_failure_maps as plot_failure_maps
from ._summary import results_table as results_table
from ._summary import summarize as summarize
from ._summary import write_outputs as write_outputs
from ._workers import ProcessRunner as ProcessRunner
from ._workers import make_runner as make_runner
