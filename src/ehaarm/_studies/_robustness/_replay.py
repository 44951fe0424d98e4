"""Replay one sample of a finished sweep: rebuild its settings from the folder's
``sweep.json``, then re-simulate sample i with its factors, scenario, gains, W(0),
saturation and horizon.

The default engine is the sweep's own: the same compiled block program (the sample in a
block of the sweep's block size, in the sweep's compute mode), extended with the save grid,
so the replayed metrics equal the sweep's bitwise and the trajectory is the one the sweep
scored. ``adaptive`` runs the sample on the library's adaptive solver instead (diffrax,
tight tolerances); the comparison of its metrics with the sweep's shows how far the fixed
step is from the converged answer, which matters most on the worst samples."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jax
import numpy as np

from ..._errors import EhaarmError, SpecError
from ..._errors import template_text as _text
from ..._model import plant_to_dict
from ..._simulate import (
    METRIC_FIELDS,
    STATUS_NAMES,
    FastSolver,
    check_engine,
    get_scenario,
    run,
    trajectory_arrays,
)
from ._config import SweepConfig
from ._sampling import VarySpec, perturbed_plant, sample_factors
from ._store import comparable_settings, load_results, read_sweep_settings
from ._workers import make_runner


def config_from_folder(out) -> tuple[SweepConfig, dict]:
    """The sweep's settings as a :class:`SweepConfig` and the raw settings (with the
    compute mode). Refuses a folder that is not a sweep, a sweep of a user's controller
    instance (rebuild it in Python), and a W(0) file whose contents changed since."""
    out = Path(out)
    spath = out / "sweep.json"
    if not out.is_dir():
        raise SpecError("from_sweep", f"{{from_sweep}} {_text(repr(str(out)))} is not a folder")
    if not spath.is_file():
        raise SpecError(
            "from_sweep",
            f"{{from_sweep}} {_text(repr(str(out)))} holds no sweep.json: not a sweep folder",
        )
    try:
        st = read_sweep_settings(out)
    except EhaarmError as err:
        raise SpecError("from_sweep", f"{{from_sweep}}: {_text(str(err))}") from None
    return config_from_settings(st, "from_sweep", f"{_text(repr(str(out)))}", spath), st


def config_from_settings(st: dict, field: str, where: str, spath) -> SweepConfig:
    """The :class:`SweepConfig` of a sweep's recorded settings ``st`` (``sweep.json``, or the
    ``sweep`` record of a falsification), checked to rebuild them exactly; a refusal names
    the option ``field`` and the file ``where`` (``spath``: its path)."""
    what = "a sweep folder" if field == "from_sweep" else "a falsification result"
    try:
        names = st["controllers"]
        vary = VarySpec(
            **{
                **st["vary"],
                "names": tuple(st["vary"]["names"]),
                "lo": tuple(st["vary"]["lo"]),
                "hi": tuple(st["vary"]["hi"]),
                **({"quanta": tuple(st["vary"]["quanta"])} if "quanta" in st["vary"] else {}),
            }
        )
        solver = FastSolver(**st["solver"])
    except (OSError, ValueError, KeyError, TypeError):
        raise SpecError(
            field, f"{{{field}}} {where} holds no readable settings: not {what}"
        ) from None
    if not isinstance(names, list):
        raise EhaarmError(
            f"{str(spath)!r} records its controllers as {names!r:.60}, not a list of "
            "names; it was edited or damaged"
        )
    if not all(isinstance(c, str) for c in names):
        raise EhaarmError(
            f"the run in {where} used a user's controller instance, which the command line "
            "cannot rebuild; replay it in Python"
        )
    w0 = st.get("w0")
    if isinstance(w0, str) and not Path(w0).is_file():
        where_from = (
            ""
            if os.path.isabs(w0)
            else " (a relative path: replay from the folder the sweep ran in)"
        )
        raise EhaarmError(
            f"the run in {where} read its W(0) from {w0!r}, which is not there{where_from}; "
            "restore that file to replay it"
        )
    try:
        cfg = _config(st, names, vary, solver)
    except EhaarmError as err:  # a value no sweep can have: not the user's options
        raise EhaarmError(
            f"{str(spath)!r} holds settings no sweep can have ({err}); it was edited or damaged"
        ) from None
    except (TypeError, ValueError, KeyError):
        raise EhaarmError(
            f"{str(spath)!r} holds malformed settings (a value of the wrong type or a missing "
            "key); it was edited or damaged"
        ) from None
    mine = json.loads(json.dumps(cfg.to_dict()))
    theirs = comparable_settings({k: v for k, v in st.items() if k != "compute"})
    if mine != theirs:
        keys = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        hint = " (the W(0) file changed since the sweep)" if "w0_sha256" in keys else ""
        raise EhaarmError(
            f"the settings rebuilt from {str(spath)!r} differ in: {', '.join(keys)}{hint}; "
            "the sample cannot be replayed as it was run"
        )
    return cfg


def _config(st: dict, names, vary: VarySpec, solver: FastSolver) -> SweepConfig:
    """The :class:`SweepConfig` of a sweep.json's settings."""
    return SweepConfig(
        scenario=st["scenario"],
        controllers=tuple(names),
        samples=st["samples"],
        seed=st["seed"],
        vary=vary,
        umax=st["umax_mA"],
        chunk=st["chunk"],
        block=st["block"],
        t1=st["t1_s"],
        solver=solver,
        w0=st["w0"],
        gains=st["gains"],
        end_stops=st["end_stops"],
        supply_bar=st.get("supply_bar"),
        supply_rise=st.get("supply_rise_s", 0.0),
        rod_mm=st.get("rod_mm"),
        delay=st.get("delay_s"),
        valve_hz=st.get("valve_hz"),
        valve_zeta=st.get("valve_zeta", 0.7),
        noise_deg=st.get("noise_deg"),
        noise_bar=st.get("noise_bar"),
        encoder_counts=st.get("encoder_counts"),
    )


@dataclasses.dataclass
class Replay:
    """One replayed sample: its factors, the trajectory-file arrays, status and t_stop, its
    metrics (a dict of the sweep's metric fields), the sweep's own metrics for it and the
    record of the plant it ran on (as trajectory files' meta has it)."""

    sample: int
    controller: str
    engine: str
    factors: dict
    arrays: dict
    status: str
    t_stop: float
    metrics: dict
    sweep_metrics: dict
    plant: dict = dataclasses.field(default_factory=dict)

    def comparison(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return [(k, self.metrics[k], self.sweep_metrics[k]) for k in METRIC_FIELDS]

    def equal(self) -> bool:
        """Whether every metric equals the sweep's bitwise (NaN = NaN)."""
        return all(np.array_equal(a, b, equal_nan=True) for _, a, b in self.comparison())


def replay_sample(
    out, sample: int | np.integer, controller: str | None = None, engine: str = "fixed"
):
    """Re-simulate sample ``sample`` of the sweep in folder ``out`` (see the module)."""

    cfg, st = config_from_folder(out)
    check_engine(engine)
    if controller is None:
        if len(cfg.labels) != 1:
            raise SpecError(
                "controller",
                f"the sweep ran {_text(', '.join(cfg.labels))}: choose one with {{controller}}",
            )
        controller = cfg.labels[0]
    if controller not in cfg.labels:
        raise EhaarmError(
            f"the sweep ran {', '.join(cfg.labels)}, not {controller!r}; choose one of them"
        )
    whole = isinstance(sample, (int, np.integer)) and not isinstance(sample, (bool, np.bool_))
    if not (whole and 0 <= sample < cfg.samples):
        raise SpecError(
            "sample",
            f"{{sample}} must be in [0, {cfg.samples - 1}] (the sweep has {cfg.samples} "
            f"samples), got {_text(sample)}",
        )
    res = load_results(out, cfg)[controller]
    sample = int(sample)
    sweep_metrics = {k: np.asarray(res[k][sample]) for k in METRIC_FIELDS}
    f = sample_factors(cfg.vary, cfg.seed, np.array([sample]))
    workers = 1 if st.get("compute") == "cpu worker processes" else 0
    rep = replay_factors(cfg, controller, f[0], sample, engine, workers)
    return dataclasses.replace(rep, sweep_metrics=sweep_metrics)


def replay_factors(cfg, controller: str, factors, index: int = 0, engine="fixed", workers=0):
    """Re-simulate the plant of one row of ``factors`` (the sweep's varied parameters) of
    the settings ``cfg``, as sample ``index`` (its sensor noise key): on the sweep's block
    program (``engine`` "fixed"; ``workers``: in a worker process, as the sweep ran) or on
    the adaptive solver. Its ``sweep_metrics`` are its own."""
    f = np.asarray(factors, dtype=float)[None, :]
    sample = int(index)
    factors = dict(zip(cfg.vary.names, f[0].tolist()))
    # the sweep's plant is the nominal one times the sample's factors (its options set, the
    # sample's noise key): the scenario's own factors (sim-uncertain's IV-C case) and options
    # are not applied on top

    nominal = cfg.nominal_plant()
    plant = perturbed_plant(cfg.vary.names, f[0], nominal)
    if nominal.sensors is not None:
        plant = dataclasses.replace(plant, sensors=plant.sensors.for_sample(sample))
    if engine == "fixed":
        devices = None if workers else jax.local_devices()[:1]
        with make_runner(cfg, controller, devices, workers, trajectory=True) as runner:
            r = runner(f, np.array([sample]))
        n = int(np.sum(np.asarray(r["traj_t"][0]) <= r["t_stop"][0]))
        arrays = {k[5:]: np.asarray(v[0])[:n] for k, v in r.items() if k.startswith("traj_")}
        metrics = {k: np.asarray(r[k][0]) for k in METRIC_FIELDS}
        status, t_stop = STATUS_NAMES[int(r["status"][0])], float(r["t_stop"][0])
    else:
        rr = run(
            dataclasses.replace(get_scenario(cfg.scenario), scales={}, options={}),
            controller,
            umax=cfg.saturation,
            t1=cfg.horizon,
            w0=cfg.w0,
            controller=cfg.controller(controller),  # as the sweep built it, its gains set
            end_stops=cfg.end_stops,
            base_plant=plant,
        )
        arrays = trajectory_arrays(rr)
        dtype = np.dtype(cfg.solver.dtype)
        metrics = {
            k: np.asarray(getattr(rr.metrics, k)).astype(
                dtype if np.asarray(getattr(rr.metrics, k)).dtype.kind == "f" else None
            )
            for k in METRIC_FIELDS
        }
        status, t_stop = rr.meta["status"], float(rr.meta["t_stop_s"])
    return Replay(
        sample=sample,
        controller=controller,
        engine=engine,
        factors=factors,
        arrays=arrays,
        status=status,
        t_stop=t_stop,
        metrics=metrics,
        sweep_metrics=metrics,
        plant=plant_to_dict(plant),
    )


def format_replay(rep: Replay) -> str:
    """A :class:`Replay` as text: the sample, controller, engine, status, stop time and
    factors; on the fixed-step engine whether its metrics equal the sweep's bitwise, on the
    adaptive one each metric beside the sweep's (:meth:`Replay.comparison`)."""
    head = (
        f"sample {rep.sample} ({rep.controller.upper()}, {rep.engine} engine): {rep.status} "
        f"at t = {rep.t_stop:g} s; factors "
        + ", ".join(f"{k} {v:.4g}" for k, v in rep.factors.items())
    )
    if rep.engine == "fixed":
        verdict = (
            "its metrics equal the sweep's bitwise"
            if rep.equal()
            else "its metrics DIFFER from the sweep's (another machine or JAX version?)"
        )
        return f"{head}\n  {verdict}"
    lines = [head, f"  {'metric':14s} {'adaptive':>22s} {'sweep (fixed)':>22s}"]
    for k, a, b in rep.comparison():
        fa = " / ".join(f"{x:.5g}" for x in np.atleast_1d(a).astype(float))
        fb = " / ".join(f"{x:.5g}" for x in np.atleast_1d(b).astype(float))
        lines.append(f"  {k:14s} {fa:>22s} {fb:>22s}")
    return "\n".join(lines)
