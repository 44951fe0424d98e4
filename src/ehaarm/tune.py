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
plants.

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
from ._studies._tuning._tune import DEFAULT_PERTURB as DEFAULT_PERTURB
from ._studies._tuning._tune import DEFAULT_RANGE as DEFAULT_RANGE
from ._studies._tuning._tune import ENGINES as ENGINES
from ._studies._tuning._tune import GRADIENT_MODES as GRADIENT_MODES
from ._studies._tuning._tune import METHODS as METHODS
from ._studies._tuning._tune import RHO_GAINS as RHO_GAINS
from ._studies._tuning._tune import Evaluator as Evaluator
from ._studies._tuning._tune import GainParam as GainParam
from ._studies._tuning._tune import LossWeights as LossWeights
from ._studies._tuning._tune import Problem as Problem
from ._studies._tuning._tune import TuneResult as TuneResult
from ._studies._tuning._tune import apply_theta as apply_theta
from ._studies._tuning._tune import batch_loss as batch_loss
from ._studies._tuning._tune import batch_losses as batch_losses
from ._studies._tuning._tune import batch_value_and_grad as batch_value_and_grad
from ._studies._tuning._tune import draw_plants as draw_plants
from ._studies._tuning._tune import evaluate as evaluate
from ._studies._tuning._tune import format_table as format_table
from ._studies._tuning._tune import gradient_mode as gradient_mode
from ._studies._tuning._tune import initial_theta as initial_theta
from ._studies._tuning._tune import make_param as make_param
from ._studies._tuning._tune import make_problem as make_problem
from ._studies._tuning._tune import parse_objective as parse_objective
from ._studies._tuning._tune import plot_history as plot_history
from ._studies._tuning._tune import rollout_cost as rollout_cost
from ._studies._tuning._tune import summarise as summarise
from ._studies._tuning._tune import tune as tune

__all__ = [
    "DEFAULT_PERTURB",
    "ENGINES",
    "GRADIENT_MODES",
    "METHODS",
    "parse_objective",
    "DEFAULT_RANGE",
    "RHO_GAINS",
    "Evaluator",
    "GainParam",
    "LossWeights",
    "Problem",
    "TuneResult",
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
    "gradient_mode",
    "initial_theta",
    "make_param",
    "make_problem",
    "plot_history",
    "rollout_cost",
    "summarise",
    "tune",
]
