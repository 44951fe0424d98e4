"""Monte Carlo robustness sweeps on the batched fixed-step closed loop.

A sweep draws plants (:class:`VarySpec`, :func:`sample_factors`), runs every controller of a
:class:`SweepConfig` on each of them with :func:`fast_rollout` (vmapped, batch-last, sharded
over devices or pinned worker processes), stores the per-sample metrics in chunk files that a
later run can resume (:func:`run_sweep`, :func:`load_results`) and summarises them
(:func:`summarize`, :func:`format_summary`, :func:`write_outputs`, :func:`results_table`),
with an exact confidence interval on every rate (:func:`clopper_pearson`) and a sample count
planned for an accuracy (:func:`hoeffding_samples`). :func:`run_degradation` traces the
probability that a requirement holds against the uncertainty's radius; :func:`replay_sample`
re-simulates one sample of a finished sweep. :func:`falsify` searches a box of the same
parameters for the plant with the smallest envelope margin (CMA-ES, gradient descent through
the fast loop, or the sweep's own random draws), :func:`run_falsification` runs and records
several methods, :func:`replay_worst` re-simulates the worst plant found.

Example::

    import ehaarm.sweep as sw

    cfg = sw.SweepConfig(scenario="sim-uncertain", controllers=("tbc",), samples=64)
    summary = sw.run_sweep(cfg, "out/sweep")
    print(sw.format_summary(summary))
    worst = summary["tbc"]["worst"][0]["sample"]
    replay = sw.replay_sample("out/sweep", worst)  # its trajectory: replay.arrays
"""

from ._studies._robustness import DEFAULT_RANGE as DEFAULT_RANGE
from ._studies._robustness import DEFAULT_VARY as DEFAULT_VARY
from ._studies._robustness import FALSIFY_FILES as FALSIFY_FILES
from ._studies._robustness import FALSIFY_METHODS as FALSIFY_METHODS
from ._studies._robustness import METHODS as METHODS
from ._studies._robustness import METRIC_FIELDS as METRIC_FIELDS
from ._studies._robustness import AbstractStageMethod as AbstractStageMethod
from ._studies._robustness import BatchRunner as BatchRunner
from ._studies._robustness import ChebyshevRK as ChebyshevRK
from ._studies._robustness import ClassicalRK as ClassicalRK
from ._studies._robustness import FalsifyResult as FalsifyResult
from ._studies._robustness import FastSolver as FastSolver
from ._studies._robustness import LowStorageRK as LowStorageRK
from ._studies._robustness import ProcessRunner as ProcessRunner
from ._studies._robustness import Replay as Replay
from ._studies._robustness import Requirement as Requirement
from ._studies._robustness import SweepConfig as SweepConfig
from ._studies._robustness import VarySpec as VarySpec
from ._studies._robustness import at_radius as at_radius
from ._studies._robustness import batch_last as batch_last
from ._studies._robustness import clopper_pearson as clopper_pearson
from ._studies._robustness import config_from_folder as config_from_folder
from ._studies._robustness import controller_digest as controller_digest
from ._studies._robustness import cpu_workers as cpu_workers
from ._studies._robustness import degradation as degradation
from ._studies._robustness import failure_maps as failure_maps
from ._studies._robustness import falsify as falsify
from ._studies._robustness import fast_rollout as fast_rollout
from ._studies._robustness import format_falsification as format_falsification
from ._studies._robustness import format_summary as format_summary
from ._studies._robustness import hoeffding_samples as hoeffding_samples
from ._studies._robustness import init_distributed as init_distributed
from ._studies._robustness import load_results as load_results
from ._studies._robustness import make_runner as make_runner
from ._studies._robustness import parse_vary as parse_vary
from ._studies._robustness import perturbed_plant as perturbed_plant
from ._studies._robustness import plot_degradation as plot_degradation
from ._studies._robustness import plot_distributions as plot_distributions
from ._studies._robustness import plot_drivers as plot_drivers
from ._studies._robustness import plot_failure_maps as plot_failure_maps
from ._studies._robustness import plot_falsification as plot_falsification
from ._studies._robustness import replay_sample as replay_sample
from ._studies._robustness import replay_worst as replay_worst
from ._studies._robustness import results_table as results_table
from ._studies._robustness import rkc_rows as rkc_rows
from ._studies._robustness import run_degradation as run_degradation
from ._studies._robustness import run_falsification as run_falsification
from ._studies._robustness import run_sweep as run_sweep
from ._studies._robustness import sample_factors as sample_factors
from ._studies._robustness import set_cpu_devices as set_cpu_devices
from ._studies._robustness import stage_method as stage_method
from ._studies._robustness import summarize as summarize
from ._studies._robustness import write_outputs as write_outputs
from ._studies._robustness._config import MAX_SAMPLES as MAX_SAMPLES
from ._studies._robustness._degradation import format_degradation as format_degradation
from ._studies._robustness._replay import format_replay as format_replay
from ._studies._robustness._sampling import ABSOLUTE as ABSOLUTE
from ._studies._robustness._sampling import check_radius_names as check_radius_names
from ._studies._robustness._sobol import format_sobol as format_sobol
from ._studies._robustness._stats import check_confidence as check_confidence
from ._studies._robustness._summary import SOBOL_NOTE as SOBOL_NOTE

__all__ = [
    "DEFAULT_RANGE",
    "DEFAULT_VARY",
    "ABSOLUTE",
    "MAX_SAMPLES",
    "METHODS",
    "METRIC_FIELDS",
    "AbstractStageMethod",
    "ChebyshevRK",
    "ClassicalRK",
    "LowStorageRK",
    "rkc_rows",
    "stage_method",
    "BatchRunner",
    "FastSolver",
    "ProcessRunner",
    "SweepConfig",
    "VarySpec",
    "parse_vary",
    "check_radius_names",
    "batch_last",
    "controller_digest",
    "cpu_workers",
    "fast_rollout",
    "format_summary",
    "load_results",
    "make_runner",
    "perturbed_plant",
    "plot_distributions",
    "plot_drivers",
    "run_sweep",
    "sample_factors",
    "set_cpu_devices",
    "init_distributed",
    "summarize",
    "check_confidence",
    "SOBOL_NOTE",
    "format_sobol",
    "write_outputs",
    "Replay",
    "Requirement",
    "at_radius",
    "clopper_pearson",
    "config_from_folder",
    "degradation",
    "hoeffding_samples",
    "plot_degradation",
    "replay_sample",
    "format_replay",
    "results_table",
    "run_degradation",
    "format_degradation",
    "failure_maps",
    "plot_failure_maps",
    "FALSIFY_FILES",
    "FALSIFY_METHODS",
    "FalsifyResult",
    "falsify",
    "format_falsification",
    "plot_falsification",
    "replay_worst",
    "run_falsification",
]
