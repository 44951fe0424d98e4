"""One scenario run, end to end: build the controller, simulate, evaluate the signals and
metrics, and lay out the trajectory file. Shared by ``ehaarm simulate`` and ``reproduce``."""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._compute import kept_jit
from .._control._backstepping import Backstepping
from .._control._gains import get_gains
from .._errors import SpecError
from .._model import plant_to_dict
from .._registry import make_controller, w0_source
from .._units import DEG
from ._adaptive import SolverOptions, simulate
from ._link import superset_plant
from ._metrics import Metrics, metrics
from ._rollout import STATUS_NAMES, Rollout
from ._scenarios import Scenario
from ._signals import Signals, signals
from ._spec import RunSpec


@dataclasses.dataclass
class RunResult:
    """One scenario run: the rollout, its signals and metrics, the wall and compile times
    [s] and the run's settings (``meta``, as recorded in trajectory files). ``compile_s``:
    tracing, lowering and XLA (or reading its result from the persistent cache) of the run's
    program in this call, 0 where an earlier run of the process built it; ``trace_s``: the
    tracing and lowering part of it; ``loaded``: whether this call loaded the program whole,
    as an earlier process kept it (nothing traced or compiled)."""

    rollout: Rollout
    signals: Signals
    metrics: Metrics
    wall_s: float
    compile_s: float
    meta: dict
    trace_s: float = 0.0
    loaded: bool = False

    def summary(self) -> dict:
        """The run's summary as plain numbers (what ``ehaarm simulate`` prints)."""
        return summary_dict(self)

    def trajectory(self) -> dict:
        """The arrays of a trajectory file (see :func:`ehaarm.save_trajectory`)."""
        return trajectory_arrays(self)


@kept_jit
def _run_jit(
    plant, ctrl, demand, q0, qdot0, p0, umax, t1, sample_period, save_dt, solver, steady_from
):
    r = simulate(
        plant,
        ctrl,
        demand,
        q0,
        qdot0=qdot0,
        p0=p0,
        t1=t1,
        umax=umax,
        sample_period=sample_period,
        save_dt=save_dt,
        solver=solver,
    )
    s = signals(r, plant, ctrl, demand, umax)
    return r, s, metrics(r, s, umax, steady_from)


@dataclasses.dataclass(frozen=True)
class _Inputs:
    """A scenario run's checked inputs: its spec, controller and plant, and the arguments of
    its program."""

    spec: RunSpec
    ctrl: object
    controller_name: str
    plant: object
    solver: SolverOptions
    args: tuple


def _inputs(
    spec,
    controller_name,
    *,
    controller=None,
    solver=None,
    base_plant=None,
    qdot0=None,
    p0=None,
    **fields,
) -> _Inputs:
    label = controller_name  # (with an instance: its label, as the meta records it)
    if not isinstance(spec, RunSpec):
        builtin = None if controller is not None else controller_name
        spec = RunSpec(scenario=spec, controller=builtin, **fields)
    elif controller_name is not None or fields:
        raise TypeError("give a RunSpec alone, or a scenario with the RunSpec's fields")
    if spec.engine != "adaptive":
        raise SpecError("engine", "{engine} of a scenario run is adaptive (diffrax)")
    if controller is None:
        if spec.controller is None:
            raise SpecError("controller", "name a {controller}: pid, tbc or annc")
        controller = make_controller(
            spec.controller, w0=spec.w0, gains=spec.gains, leak_to=spec.leak_to
        )
    ctrl = controller
    controller_name = label or spec.controller or type(ctrl).__name__.lower()
    plant = spec.plant(base=base_plant)
    demand = spec.scenario_obj.demand()
    period = spec.period
    spec.check_start(plant, ctrl.ppc, demand)
    if solver is None:
        solver = SolverOptions(max_steps=spec.step_budget)
        if spec.dt is not None:
            solver = dataclasses.replace(solver, fixed=True, dt=spec.dt)
    qdot0 = jnp.zeros(2) if qdot0 is None else jnp.asarray(qdot0, dtype=float)
    p0 = jnp.zeros(2) if p0 is None else jnp.asarray(p0, dtype=float)
    args = (
        superset_plant(plant, period),  # one program for the options that are data
        ctrl,
        demand,
        spec.q0(),
        qdot0,
        p0,
        jnp.asarray(spec.saturation, dtype=float),
        float(spec.horizon),
        period,
        float(spec.save_dt),
        solver,
        float(spec.steady_from),
    )
    return _Inputs(spec, ctrl, controller_name, plant, solver, args)


def run(
    spec: RunSpec | Scenario,
    controller_name: str | None = None,
    *,
    controller=None,
    solver: SolverOptions | None = None,
    base_plant=None,
    qdot0=None,
    p0=None,
    seed: int = 0,
    **fields,
) -> RunResult:
    """Run one scenario with one controller: ``spec`` (:class:`RunSpec`), or a scenario with
    the controller's name and any other of the :class:`RunSpec` fields as keywords (``run(sc,
    "tbc", t1=2.0, delay=0.005)``). ``controller``: an instance in place of the built-in one
    the spec names (``controller_name`` is then its label); ``solver``: the adaptive
    engine's options; ``base_plant`` replaces the nominal plant that the scenario's factors
    multiply; ``qdot0`` [rad/s] and ``p0`` [Pa] set the initial velocity and load pressure
    (default zero); ``seed`` is recorded. The spec is checked before any work."""
    inputs = _inputs(
        spec,
        controller_name,
        controller=controller,
        solver=solver,
        base_plant=base_plant,
        qdot0=qdot0,
        p0=p0,
        **fields,
    )
    spec, ctrl, plant, args = inputs.spec, inputs.ctrl, inputs.plant, inputs.args
    controller_name, solver = inputs.controller_name, inputs.solver
    scenario = spec.scenario_obj
    umax, t1, period, save_dt = spec.saturation, spec.horizon, spec.period, spec.save_dt
    steady_from = spec.steady_from
    q0, qdot0, p0 = args[3:6]
    compiled, compile_s, trace_s, loaded = _run_jit.compiled(*args)
    t0 = time.perf_counter()
    r, s, m = compiled(*args)
    jax.block_until_ready(m)
    wall = time.perf_counter() - t0
    if period is not None and plant.sensors is None and plant.delay == 0:
        r = dataclasses.replace(r, measured=None, u_applied=None)  # the law read the state
    meta = {
        "scenario": scenario.name,
        "paper_section": scenario.paper,
        "demand": scenario.demand_text(),
        "controller": controller_name,
        "plant": plant_to_dict(plant),
        "plant_scales": {**scenario.scales, **dict(spec.scales)},
        "controller_params": controller_params(ctrl),
        "w0": w0_source(controller_name, spec.w0),
        "umax_mA": umax,
        "t1_s": t1,
        "q0_deg": (np.asarray(q0) / DEG).tolist(),
        "qdot0_rad_s": np.asarray(qdot0).tolist(),
        "p0_Pa": np.asarray(p0).tolist(),
        "end_stops": plant.stops is not None,
        "control": "continuous"
        if period is None
        else f"sampled, period {period} s (zero-order hold)",
        "sample_period_s": period,
        "save_dt_s": save_dt,
        "solver": solver.to_dict(),
        "seed": seed,
        "steady_from_s": steady_from,
        "status": STATUS_NAMES[int(r.status)],
        "t_stop_s": float(r.t_stop),
        "num_steps": int(r.num_steps),
    }
    return RunResult(
        rollout=r,
        signals=s,
        metrics=m,
        wall_s=wall,
        compile_s=compile_s,
        meta=meta,
        trace_s=trace_s,
        loaded=loaded,
    )


def program_key(spec: RunSpec | Scenario, controller_name: str | None = None, **kwargs) -> tuple:
    """The key of the compiled program that :func:`run` with the same arguments runs:
    runs with equal keys share one program (checks the spec as :func:`run` does, and builds
    nothing)."""
    kwargs.pop("seed", None)  # (recorded only)
    return _run_jit.signature(*_inputs(spec, controller_name, **kwargs).args)


def controller_params(ctrl) -> dict:
    out = {"type": type(ctrl).__name__, "gains": get_gains(ctrl)}
    if isinstance(ctrl, Backstepping):
        out["ppc"] = {
            "k_lo_deg": (np.asarray(ctrl.ppc.k_lo) / DEG).tolist(),
            "k_hi_deg": (np.asarray(ctrl.ppc.k_hi) / DEG).tolist(),
        }
        out["model_term"] = type(ctrl.model).__name__
        if hasattr(ctrl.model, "friction_at"):  # the TBC's friction compensation
            out["friction_at"] = ctrl.model.friction_at
        if hasattr(ctrl.model, "accel_tau"):
            out["accel_tau_s"] = float(ctrl.model.accel_tau)
            out["nodes"] = [ctrl.model.net1.nodes, ctrl.model.net2.nodes]
    return out


def trajectory_arrays(res: RunResult) -> dict:
    """The trajectory file's arrays (docs/formats.md), truncated to the valid part of the run."""
    r, s = res.rollout, res.signals
    keep = np.asarray(r.valid)
    n = int(keep.sum())
    out = {
        "t": np.asarray(r.ts)[:n],
        "q": np.asarray(r.q)[:n],
        "qdot": np.asarray(r.qdot)[:n],
        "p_L": np.asarray(r.p_L)[:n],
        "q_d": np.asarray(s.q_d)[:n],
        "u": np.asarray(s.u)[:n],
        "u_cmd": np.asarray(s.u_cmd)[:n],
        "e": np.asarray(s.e)[:n],
        "bound_lo": np.asarray(s.bound_lo)[:n],
        "bound_hi": np.asarray(s.bound_hi)[:n],
        "tau_contact": np.asarray(s.tau_contact)[:n],
    }
    if r.measured is not None:  # what the sampled law read (sensors or a delay)
        out["q_meas"] = np.asarray(r.measured[0])[:n]
    if r.p_b is not None:  # the chambers: p_a = p_L + alpha p_b
        alpha = float(res.meta["plant"]["hydraulics"]["area_ratio"])
        out["p_b"] = np.asarray(r.p_b)[:n]
        out["p_a"] = out["p_L"] + alpha * out["p_b"]
    if isinstance(r.ctrl, dict) and "W1" in r.ctrl:
        out["F_hat"] = np.asarray(s.F_hat)[:n]
        out["F_true"] = np.asarray(s.F_true)[:n]
        out["W1"] = np.asarray(r.ctrl["W1"])[:n]
        out["W2"] = np.asarray(r.ctrl["W2"])[:n]
    return out


def summary_dict(res: RunResult) -> dict:
    """The run's summary as recorded in its trajectory file (``meta["summary"]``): status, stop
    time [s], steady max |e| and RMS |e| per joint [deg], peak applied and commanded current
    [mA], saturated fraction, whether the PPC envelope held, the first violation [s] (inf: none),
    the minimum envelope margin, time on the end stops per joint [s], solver steps, wall and
    compile time [s]."""
    m = res.metrics
    return {
        "status": res.meta["status"],
        "t_stop_s": res.meta["t_stop_s"],
        "steady_max_abs_e_deg": np.asarray(m.steady_max_e).tolist(),
        "rms_e_deg": np.asarray(m.rms_e).tolist(),
        "peak_u_mA": np.asarray(m.peak_u).tolist(),
        "peak_u_cmd_mA": np.asarray(m.peak_u_cmd).tolist(),
        "saturated_fraction": float(m.sat_frac),
        "envelope_held": bool(m.envelope_held) and res.meta["status"] == "ok",
        "first_violation_s": float(m.t_violation),
        "min_envelope_margin": float(m.min_margin),
        "time_on_stops_s": np.asarray(m.t_contact).tolist(),
        "solver_steps": res.meta["num_steps"],
        "wall_s": res.wall_s,
        "compile_s": res.compile_s,
    }


def format_run_summary(res: RunResult) -> str:
    """The run's summary as text, a few lines (what ``ehaarm simulate`` prints)."""
    d = summary_dict(res)
    e, u, uc = d["steady_max_abs_e_deg"], d["peak_u_mA"], d["peak_u_cmd_mA"]
    lines = [
        f"{res.meta['scenario']} / {res.meta['controller']}: status {d['status']}"
        + (
            ""
            if d["status"] == "ok"
            else f" at t = {d['t_stop_s']:.3f} s (data after that point discarded)"
        ),
        f"  steady max |e| (t >= {res.meta['steady_from_s']:g} s): "
        + (
            f"joint 1 {e[0]:.3f} deg, joint 2 {e[1]:.3f} deg"
            if math.isfinite(e[0])
            else "none (the run "
            + (
                f"ends before {res.meta['steady_from_s']:g} s)"
                if res.meta["t1_s"] < res.meta["steady_from_s"]
                else "stopped early)"
            )
        ),
        f"  peak |u| applied: {u[0]:.1f}, {u[1]:.1f} mA; commanded: {uc[0]:.1f}, {uc[1]:.1f} mA; "
        f"saturated {100 * d['saturated_fraction']:.1f} % of the time",
        "  PPC envelope held: "
        + (
            "yes"
            if d["envelope_held"]
            else f"NO (first outside at t = {d['first_violation_s']:.2f} s)"
            if math.isfinite(d["first_violation_s"])
            else "NO (run stopped)"
        ),
        "  time on the end stops: "
        + (
            "(no end stops)"
            if not res.meta.get("end_stops", True)
            else f"joint 1 {d['time_on_stops_s'][0]:.2f} s, joint 2 {d['time_on_stops_s'][1]:.2f} s"
        ),
        f"  solver steps {d['solver_steps']}, wall {d['wall_s']:.2f} s (+ compile {d['compile_s']:.1f} s)",
    ]
    return "\n".join(lines)
