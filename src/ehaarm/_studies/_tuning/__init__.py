"""Gain tuning through the closed loop: Adam on the gradient, or CMA-ES, on a
parametrisation of the gains that keeps them admissible by construction (``_param``), over a
batch of perturbed plants (``_problem``), on a cost of the rollouts (``_loss``) whose batch
objectives and gradients one evaluator computes (``_evaluate``); the search (``_search``)
chooses the best step on validation plants, and the study (``_study``) compares before and
after on held-out plants (``_heldout``), decides whether the tuning improved on the start
and makes the gains document that ``ehaarm tune`` writes.
"""

from ..._simulate import ENGINES as ENGINES
from .._robustness._sampling import DEFAULT_RANGE as DEFAULT_RANGE
from ._evaluate import FORWARD_MAX_PARAMS as FORWARD_MAX_PARAMS
from ._evaluate import GRADIENT_MODES as GRADIENT_MODES
from ._evaluate import PLANT_BLOCK as PLANT_BLOCK
from ._evaluate import Evaluator as Evaluator
from ._evaluate import batch_loss as batch_loss
from ._evaluate import batch_losses as batch_losses
from ._evaluate import batch_value_and_grad as batch_value_and_grad
from ._evaluate import gradient_mode as gradient_mode
from ._heldout import evaluate as evaluate
from ._heldout import format_table as format_table
from ._heldout import summarise as summarise
from ._loss import DIVERGED_MARGIN as DIVERGED_MARGIN
from ._loss import E_CAP_DEG as E_CAP_DEG
from ._loss import U_CAP_MA as U_CAP_MA
from ._loss import LossWeights as LossWeights
from ._loss import parse_objective as parse_objective
from ._loss import pressure_instability as pressure_instability
from ._loss import rollout_cost as rollout_cost
from ._param import DEFAULT_TUNE as DEFAULT_TUNE
from ._param import RHO_GAINS as RHO_GAINS
from ._param import GainParam as GainParam
from ._param import apply_theta as apply_theta
from ._param import initial_theta as initial_theta
from ._param import make_param as make_param
from ._problem import DEFAULT_PERTURB as DEFAULT_PERTURB
from ._problem import Problem as Problem
from ._problem import draw_plants as draw_plants
from ._problem import make_problem as make_problem
from ._search import METHODS as METHODS
from ._search import TuneResult as TuneResult
from ._search import plot_history as plot_history
from ._search import tune as tune
from ._study import TuneStudy as TuneStudy
from ._study import gains_document as gains_document
from ._study import held_out_comparison as held_out_comparison
from ._study import improvement as improvement
from ._study import tune_study as tune_study
