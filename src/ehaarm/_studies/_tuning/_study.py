"""The tuning study that ``ehaarm tune`` runs: tune (:func:`tune`), compare the start and the
tuned gains on held-out plants (:func:`held_out_comparison`), decide whether the tuning
improved on the start (:func:`improvement`), and the gains document, the JSON the command
writes (:func:`gains_document`); :func:`tune_study` does all four.

The decision: with held-out plants, the tuned gains improved when the 95 % Student-t
interval of their mean change of the loss, plant by plant against the start on the same
plants, lies below zero (a change within the plants' noise is no improvement); without,
when the best step is past the start and its validation objective is below the start's. A
study that did not improve keeps the start gains in its document.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence

from ..._control._gains import get_gains, set_gains
from ..._errors import SpecError, check_seed
from ..._version import __version__
from .._robustness._sampling import DEFAULT_RANGE
from ._heldout import evaluate, paired_change, summarise
from ._problem import Problem
from ._search import MAX_PLANTS, TuneResult, tune

LOSS_ON = "validation plants (seed --seed, after the training plants)"
LOSS_UNITS = "deg^2 (time average over the horizon)"


@dataclasses.dataclass
class TuneStudy:
    """The outcome of :func:`tune_study`.

    Attributes:
        result: the tuner's result.
        tune_s: wall time of the tuning [s].
        heldout: the held-out record, ``{"seed", "factor_range", "table"}`` (``table``: the
            :func:`held_out_comparison` rows), or None without held-out plants.
        improved: the :func:`improvement` decision.
        improved_on: what it was decided on.
        document: the gains document (:func:`gains_document`).
    """

    result: TuneResult
    tune_s: float
    heldout: dict | None
    improved: bool
    improved_on: str
    document: dict


def held_out_comparison(
    controller,
    tuned_gains: Mapping,
    problem: Problem,
    *,
    n: int = 256,
    seed: int = 0,
    factor_range=DEFAULT_RANGE,
    paper: Mapping | None = None,
    compare: Mapping[str, Mapping] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """The held-out table: :func:`summarise` of :func:`evaluate` on ``n`` plants drawn with
    ``seed``, one row per label: "paper" (the gains ``paper`` set on ``controller``, so with
    its W(0) and filter; first, and only where they differ from the start), "start" (the
    ``controller``), "tuned" (``tuned_gains`` on it), and "compare LABEL" for each of
    ``compare`` (gain sets by label, set as shared gains). ``progress`` receives one line per
    row as it is done."""
    tuned = set_gains(controller, dict(tuned_gains))
    rows = {"start": controller, "tuned": tuned}
    if paper is not None:
        ref = set_gains(controller, dict(paper))
        if get_gains(ref) != get_gains(controller):
            rows = {"paper": ref, **rows}
    for label, g in (compare or {}).items():
        rows[f"compare {label}"] = set_gains(controller, dict(g), shared=True)
    table, losses = {}, {}
    for label, c in rows.items():
        t0 = time.perf_counter()
        ev = evaluate(c, problem, n=n, seed=seed, factor_range=factor_range)
        table[label] = summarise(ev)
        losses[label] = ev["loss_total"]
        if progress is not None:
            progress(f"held-out {label}: {n} plants in {time.perf_counter() - t0:.0f} s")
    # the tuned gains against the start on the same plants, plant by plant
    table["tuned"]["change_from_start"] = paired_change(losses["start"], losses["tuned"])
    return table


def improvement(result: TuneResult, table: Mapping | None = None) -> tuple[bool, str]:
    """Whether the tuning improved on the start, and what that was decided on: with a
    held-out ``table`` (:func:`held_out_comparison`), the whole 95 % interval of the mean
    per-plant change of the loss below zero (one plant: the change itself); without, a best
    step past the start whose validation objective is below the start's."""
    if table is not None:
        before, after = table["start"], table["tuned"]
        ch = after["change_from_start"]
        lo, hi = ch["ci"]
        n = ch["plants"]
        if n == 1 or math.isnan(hi):
            improved = ch["mean"] < 0 if n == 1 else after["loss_mean"] < before["loss_mean"]
            why = "1 plant: no interval" if n == 1 else "a loss not finite: no interval"
        else:
            improved = hi < 0
            why = f"change per plant {ch['mean']:+.4g}, {100 * ch['confidence']:g} % CI [{lo:+.4g}, {hi:+.4g}]"
        return bool(improved), (
            f"held-out mean loss on {n} plants {before['loss_mean']:.4g} -> "
            f"{after['loss_mean']:.4g}; {why}"
        )
    improved = result.best_step > 0 and result.loss_after < result.loss_before
    return bool(improved), "validation objective (no held-out plants: --heldout 0)"


def gains_document(
    result: TuneResult,
    *,
    improved: bool,
    improved_on: str,
    start: Mapping | None = None,
    settings: Mapping | None = None,
    heldout: Mapping | None = None,
    tune_s: float | None = None,
    command: str | None = None,
    w0: str | None = None,
) -> dict:
    """The gains document (the JSON ``ehaarm tune`` writes): ``gains``, the given ``start``
    gains updated with the tuned ones where the tuning ``improved``, else with the start
    values of the tuned gains; the validation losses before and after, the start gains, the
    best step, ``settings`` (written as given), the history, ``meta`` (package version,
    ``command``, ``w0``, ``tune_s``), the ``heldout`` record where given, and the decision
    (``improved``, ``improved_on``)."""
    chosen = result.gains if improved else result.start_gains
    doc = {
        "gains": {**(start or {}), **chosen},
        "loss_before": result.loss_before,
        "loss_after": result.loss_after,
        "loss_on": LOSS_ON,
        "start_gains": result.start_gains,
        "best_step": result.best_step,
        "settings": dict(settings or {}),
        "history": result.history,
        "meta": {
            "package_version": __version__,
            "command": command,
            "w0": w0,
            "tune_wall_s": tune_s,
            "loss_units": LOSS_UNITS,
        },
    }
    if heldout is not None:
        doc["heldout"] = dict(heldout)
    doc["improved"] = bool(improved)
    doc["improved_on"] = improved_on
    return doc


def tune_study(
    controller,
    problem: Problem,
    names: Sequence[str],
    *,
    seed: int = 1,
    factor_range=DEFAULT_RANGE,
    start: Mapping | None = None,
    heldout: int = 256,
    heldout_seed: int = 0,
    paper: Mapping | None = None,
    compare: Mapping[str, Mapping] | None = None,
    settings: Mapping | None = None,
    command: str | None = None,
    w0: str | None = None,
    progress: Callable[[str], None] | None = None,
    **options,
) -> TuneStudy:
    """The study of ``ehaarm tune``: :func:`tune` the gains ``names`` of ``controller``
    (``seed``, ``factor_range``, ``progress`` and ``options``, e.g. ``batch``, ``steps``,
    ``method``, go to it), then, with ``heldout`` > 0, :func:`held_out_comparison` on
    ``heldout`` plants drawn with ``heldout_seed`` (``paper``, ``compare``), the
    :func:`improvement` decision and the :func:`gains_document` (``start``, ``settings``,
    ``command``, ``w0``). ``progress`` also receives a line when the tuning is done and one
    per held-out row."""
    check_seed(seed, "seed")
    check_seed(heldout_seed, "heldout_seed")
    if not 0 <= heldout <= MAX_PLANTS:
        raise SpecError(
            "heldout", f"{{heldout}} must be in [0, {MAX_PLANTS}] plants, got {heldout}"
        )
    if heldout and heldout_seed == seed:
        raise SpecError(
            "heldout_seed", "{heldout_seed} must differ from {seed} (held-out plants must be new)"
        )
    for g in (compare or {}).values():  # a bad set fails before any work
        set_gains(controller, dict(g), shared=True)
    t0 = time.perf_counter()
    res = tune(
        controller,
        problem,
        names,
        seed=seed,
        factor_range=factor_range,
        progress=progress,
        **options,
    )
    tune_s = time.perf_counter() - t0
    if progress is not None:
        progress(
            f"tuned in {tune_s:.0f} s ({res.method}, {problem.engine} engine): validation "
            f"objective {res.loss_before:.4f} -> {res.loss_after:.4f} deg^2 "
            f"(step {res.best_step})"
        )
    record = None
    if heldout:
        table = held_out_comparison(
            controller,
            res.gains,
            problem,
            n=heldout,
            seed=heldout_seed,
            factor_range=factor_range,
            paper=paper,
            compare=compare,
            progress=progress,
        )
        record = {"seed": heldout_seed, "factor_range": list(factor_range), "table": table}
    improved, basis = improvement(res, None if record is None else record["table"])
    doc = gains_document(
        res,
        improved=improved,
        improved_on=basis,
        start=start,
        settings=settings,
        heldout=record,
        tune_s=tune_s,
        command=command,
        w0=w0,
    )
    return TuneStudy(
        result=res,
        tune_s=tune_s,
        heldout=record,
        improved=improved,
        improved_on=basis,
        document=doc,
    )
