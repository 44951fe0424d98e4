"""Gain tuning through the closed loop: Adam on the gradient (forward or reverse mode
through the sweep's fixed-step loop, or reverse mode through diffrax with
``engine="adaptive"``) or CMA-ES (evosax, forward rollouts only), on log-gains, over a batch
of perturbed plants; the best step is chosen on validation plants. An :class:`Evaluator`
runs the rollouts in blocks on the local devices or in pinned worker processes.

A :class:`Problem` (built by :func:`make_problem` from a scenario) fixes everything a
rollout needs except the gains and the plant; :func:`tune` runs Adam on the log-gains
(:class:`GainParam`), or CMA-ES with ``method="cmaes"``, over a batch of perturbed plants
drawn like the sweep's, and
:func:`evaluate` / :func:`summarise` / :func:`format_table` score a controller on held-out
plants. :func:`tune_study` is the study of ``ehaarm tune``: it tunes, compares the start and
the tuned gains on held-out plants (:func:`held_out_comparison`), decides whether the tuning
improved on the start (:func:`improvement`) and makes the gains document that the command
writes (:func:`gains_document`), in a :class:`TuneStudy`.

Example::

    import ehaarm
    import ehaarm.tune as tn

    problem = tn.make_problem(ehaarm.get_scenario("sim-uncertain"), t1=2.0)
    result = tn.tune(ehaarm.tbc(), problem, ("C1", "C2"), batch=4, steps=5)
    print(result.loss_before, "->", result.loss_after)
"""

from ._control._gains import bench_gains as bench_gains
from ._control._gains import bench_gains_path as bench_gains_path
from ._control._gains import load_gains_file as load_gains_file
from ._studies._tuning import DEFAULT_PERTURB as DEFAULT_PERTURB
from ._studies._tuning import DEFAULT_RANGE as DEFAULT_RANGE
from ._studies._tuning import DEFAULT_TUNE as DEFAULT_TUNE
from ._studies._tuning import ENGINES as ENGINES
from ._studies._tuning import GRADIENT_MODES as GRADIENT_MODES
from ._studies._tuning import METHODS as METHODS
from ._studies._tuning import RHO_GAINS as RHO_GAINS
from ._studies._tuning import Evaluator as Evaluator
from ._studies._tuning import GainParam as GainParam
from ._studies._tuning import LossWeights as LossWeights
from ._studies._tuning import Problem as Problem
from ._studies._tuning import TuneResult as TuneResult
from ._studies._tuning import TuneStudy as TuneStudy
from ._studies._tuning import apply_theta as apply_theta
from ._studies._tuning import batch_loss as batch_loss
from ._studies._tuning import batch_losses as batch_losses
from ._studies._tuning import batch_value_and_grad as batch_value_and_grad
from ._studies._tuning import draw_plants as draw_plants
from ._studies._tuning import evaluate as evaluate
from ._studies._tuning import format_table as format_table
from ._studies._tuning import gains_document as gains_document
from ._studies._tuning import gradient_mode as gradient_mode
from ._studies._tuning import held_out_comparison as held_out_comparison
from ._studies._tuning import improvement as improvement
from ._studies._tuning import initial_theta as initial_theta
from ._studies._tuning import make_param as make_param
from ._studies._tuning import make_problem as make_problem
from ._studies._tuning import parse_objective as parse_objective
from ._studies._tuning import plot_history as plot_history
from ._studies._tuning import rollout_cost as rollout_cost
from ._studies._tuning import summarise as summarise
from ._studies._tuning import tune as tune
from ._studies._tuning import tune_study as tune_study

__all__ = [
    "DEFAULT_PERTURB",
    "ENGINES",
    "GRADIENT_MODES",
    "METHODS",
    "parse_objective",
    "DEFAULT_RANGE",
    "RHO_GAINS",
    "DEFAULT_TUNE",
    "Evaluator",
    "GainParam",
    "LossWeights",
    "Problem",
    "TuneResult",
    "TuneStudy",
    "apply_theta",
    "bench_gains",
    "bench_gains_path",
    "load_gains_file",
    "batch_loss",
    "batch_losses",
    "batch_value_and_grad",
    "draw_plants",
    "evaluate",
    "format_table",
    "gains_document",
    "gradient_mode",
    "held_out_comparison",
    "improvement",
    "initial_theta",
    "make_param",
    "make_problem",
    "plot_history",
    "rollout_cost",
    "summarise",
    "tune",
    "tune_study",
]
