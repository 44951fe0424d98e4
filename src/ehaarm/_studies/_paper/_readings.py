"""The readings study (``ehaarm reproduce --readings``): each choice the paper leaves open is
a named *reading* with our default and its alternatives; every statement of every claim is
re-scored under each alternative alone (from the default) and under one combination declared
in advance from the paper's text (see docs/readings.md). There is no search over
combinations: that would tune the readings into agreement with the paper.

The families (field of :class:`Reading`: default, alternatives):

- ``end_stops``: "range" (stops at the joint ranges of section IV), "off" (no stops),
  "stroke" (stops at the ends of the cylinders' 80 mm stroke, the joint ranges' 74.6 and
  71.4 mm of rod travel centred in it; see :func:`stroke_stops`);
- ``start``: "rest" (at rest on the lower stops, p_L = 0), "demand" (at rest on the demand
  q(0) = q_d(0)), "hold" (on the lower stops with p_L(0) = G / (l A_p), the load pressure
  that holds the simulated arm against gravity);
- ``friction``: "coulomb" (mu tanh(qdot / friction_speed), friction_speed 0.1, 0.03 or 0.01
  rad/s) or "viscous" (the force viscous x rod velocity, with the coefficient 500 of Table I
  read as N s/m and no Coulomb part). The TBC's nominal model follows the reading (it is
  the exact nominal model by design); the ANNC's W(0) is the default one throughout;
- ``z2_units``: the error unit of the adaptive law (29): "rad" (rad/s) or "deg" (deg/s,
  as the PPC bounds are stated): Gamma x 180/pi and eta x pi/180;
- ``leak_to``: the leakage of (29) towards "zero" (as printed) or the "prior" W(0);
- ``w0``: "trained" (the shipped W(0), centres and widths trained), "fixed" (fixed
  Halton centres and sigma^2 = 1, as section IV states, shipped as ``data/w0_fixed.npz``) or
  "incremental" (nodes added until the MSE goals are met, as MATLAB's newrb does, sigma^2 =
  1, ``data/w0_incremental.npz``, made by ``scripts/make_w0_incremental.py``);
- ``accel_tau``: the time constant of the ANNC's qddot estimate, 2 ms (default), 1 ms or
  10 ms (a sampled ANNC uses max(tau, T): 5 ms on the bench for 1 and 2 ms);
- ``qddot``: the ANNC's qddot from that "filter" or, as an upper bound, the "exact" qddot
  of the simulated plant (an oracle no real ANNC has);
- ``supply``: the servo valves' load flow by the paper's linear model (2)-(3), "none", or
  through orifices fed by the bench pump's "50bar" supply (:class:`ehaarm.Hydraulics`),
  constant from t = 0 or, "50bar-rise", built up linearly from 0 over ``SUPPLY_RISE_S``
  (3.5 s, the middle of V-A's "approximately 2-5 s" of pressure preparation);
- ``bench``: the bench runs on the "paper"'s plant, or on the "real" bench's (the options of
  ``bench-a-real`` and ``bench-b-real``: supply, chambers, valve dynamics, command delay,
  sensors; the sim-* runs keep the default), its laws reading the force's load pressure
  p_a - alpha p_b or, "real-difference", the transducers' p_a - p_b, as the paper plots it
  (``RunSpec.pressure_reading``);
- ``tbc_friction``: the TBC compensates the cylinder friction at the virtual velocity
  "alpha1" (default) or at the measured "qdot", as (21) prints it (see
  :class:`ehaarm.NominalModel`); the ANNC's W(0) is the default one throughout.

The "rest" start is on the reading's own lower stops (the stroke reading starts lower); with
``end_stops="off"`` it is the joint ranges' lower ends, where nothing holds the arm.

Runs are the ten the claims are scored on (the paper's comparisons, without the diagnosis
runs of ``ehaarm reproduce``), on the adaptive path (the sweep's batched loop varies plant
factors only, and the bench scenarios are sampled). A reading re-runs only the controllers
it changes: the ANNC-only families reuse the default PID and TBC runs.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..._compute import run_many, run_threads
from ..._control._backstepping import NominalModel
from ..._control._gains import BENCH_CONTROLLERS, set_gains
from ..._control._gains import bench_gains as shipped_bench_gains
from ..._errors import EhaarmError
from ..._io import OutputFolder, json_text, load_npz, shipped_weights_path, write_all
from ..._model import (
    JOINT_RANGE_DEG,
    STROKE_M,
    EndStops,
    Hydraulics,
    Plant,
    cylinder_length,
    force_arm,
    gravity,
)
from ..._registry import make_controller
from ..._simulate import SCENARIOS, SolverOptions, program_key, run, trajectory_arrays
from ..._units import DEG
from ._claims import score_claims
from ._report import programs_text
from ._reproduce import COMPARISONS, horizon, scored_arrays, training_record

SUPPLY_RISE_S = 3.5  # V-A: "approximately 2-5 s" of energy storage and pressure preparation
VISCOUS_READING_NS_PER_M = 500.0  # Table I's mu = 500 "s/m", read as a viscous coefficient


@dataclasses.dataclass(frozen=True)
class Reading:
    """One reading of every open choice (see the module docstring for the values)."""

    end_stops: str = "range"
    start: str = "rest"
    friction: str = "coulomb"
    friction_speed: float = 0.1  # [rad/s]
    z2_units: str = "rad"
    leak_to: str = "zero"
    w0: str = "trained"
    accel_tau: float = 2e-3  # [s]
    qddot: str = "filter"
    supply: str = "none"
    bench: str = "paper"
    tbc_friction: str = "alpha1"

    def __post_init__(self):
        for name, allowed in _ALLOWED.items():
            if getattr(self, name) not in allowed:
                raise EhaarmError(f"reading {name}={getattr(self, name)!r}: choose from {allowed}")

    def changed(self) -> dict:
        """The fields that differ from the default reading."""
        d = Reading()
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != getattr(d, f.name)
        }

    def for_scenario(self, scenario: str) -> "Reading":
        """The reading of a run of ``scenario``: the supply's build-up is the bench's pressure
        preparation (V-A), so the simulation scenarios (sim-*) run without a supply under it
        (their unsaturated laws, facing no pressure, would command unbounded currents); the
        real bench's effects belong to the bench runs only."""
        if self.supply == "50bar-rise" and not scenario.startswith("bench"):
            return dataclasses.replace(self, supply="none")
        if self.bench != "paper" and not scenario.startswith("bench"):
            return dataclasses.replace(self, bench="paper")
        return self

    def affects(self, controller: str) -> tuple:
        """The part of this reading that changes a run of ``controller`` (its cache key)."""
        own = {"annc": _ANNC_ONLY, "tbc": _TBC_ONLY}.get(controller, ())
        fields = _ALL_CONTROLLERS + own
        return tuple((f, getattr(self, f)) for f in fields)


_ALLOWED = {
    "end_stops": ("range", "off", "stroke"),
    "start": ("rest", "demand", "hold"),
    "friction": ("coulomb", "viscous"),
    "friction_speed": (0.1, 0.03, 0.01),
    "z2_units": ("rad", "deg"),
    "leak_to": ("zero", "prior"),
    "w0": ("trained", "fixed", "incremental"),
    "accel_tau": (2e-3, 1e-3, 1e-2),
    "qddot": ("filter", "exact"),
    "supply": ("none", "50bar", "50bar-rise"),
    "bench": ("paper", "real", "real-difference"),
    "tbc_friction": ("alpha1", "qdot"),
}
_ALL_CONTROLLERS = ("end_stops", "start", "friction", "friction_speed", "supply", "bench")
_ANNC_ONLY = ("z2_units", "leak_to", "w0", "accel_tau", "qddot")
_TBC_ONLY = ("tbc_friction",)

# The combination declared from the paper's text before the study was run (argued in
# docs/readings.md): stops at the stated joint ranges, the large initial error that Fig. 5's
# >100 mA start-up implies, the sgn of (5) (sharpest tanh), errors in degrees as the PPC
# bounds are stated, (29) as printed, and the fixed centres with sigma^2 = 1 of section IV.
DECLARED = Reading(friction_speed=0.01, z2_units="deg", w0="fixed")


def study_readings() -> list[tuple[str, Reading]]:
    """(name, reading): the default, every alternative alone, and the declared combination."""
    out = [("default", Reading())]
    for field, values in _ALLOWED.items():
        for v in values[1:]:
            if field == "friction_speed":
                out.append((f"friction=coulomb, eps={v:g} rad/s", Reading(friction_speed=v)))
            else:
                out.append(
                    (
                        f"{field}={v:g}" if isinstance(v, float) else f"{field}={v}",
                        Reading(**{field: v}),
                    )
                )
    out.append(("declared combination", DECLARED))
    return out


def stroke_stops(stroke: float = STROKE_M) -> EndStops:
    """End stops at the ends of the cylinders' full stroke: the rod travel of each joint's
    range of section IV, extended equally at both ends to ``stroke`` [m] (the cylinder
    length c(q) inverted by bisection)."""
    from scipy.optimize import brentq  # here, not at the top: it takes seconds to import

    act = Plant().actuator

    def length(q, j):
        return float(cylinder_length(act, jnp.full(2, q))[j])

    lower, upper = [], []
    for j, (lo_deg, hi_deg) in enumerate(JOINT_RANGE_DEG):
        lo, hi = lo_deg * DEG, hi_deg * DEG
        extra = (stroke - (length(hi, j) - length(lo, j))) / 2
        if extra < 0:
            raise EhaarmError(f"stroke {stroke} m is shorter than joint {j + 1}'s rod travel")
        c_lo, c_hi = length(lo, j) - extra, length(hi, j) + extra
        lower.append(brentq(lambda q, j=j, c=c_lo: length(q, j) - c, lo - 1.0, lo))
        upper.append(
            brentq(lambda q, j=j, c=c_hi: length(q, j) - c, hi, math.pi - float(act.eps[j]))
        )
    return EndStops(lower=tuple(lower), upper=tuple(upper))


def reading_plant(r: Reading) -> Plant:
    """The nominal plant of a reading (before a scenario's factors)."""
    plant = Plant()
    stops = {"range": plant.stops, "off": None, "stroke": None}[r.end_stops]
    if r.end_stops == "stroke":
        stops = stroke_stops()
    arm = plant.arm
    if r.friction == "viscous":
        arm = dataclasses.replace(
            arm, mu=jnp.asarray(0.0), viscous=jnp.asarray(VISCOUS_READING_NS_PER_M)
        )
    arm = dataclasses.replace(arm, friction_speed=jnp.asarray(r.friction_speed))
    hyd = {
        "none": None,
        "50bar": Hydraulics(supply=50e5),
        "50bar-rise": Hydraulics(supply=50e5, rise=SUPPLY_RISE_S),
    }[r.supply]
    return dataclasses.replace(plant, arm=arm, stops=stops, hydraulics=hyd)


def reading_scenario(r: Reading, name: str):
    """The scenario a run of ``name`` takes under reading ``r``: on the real bench, the
    bench's ``-real`` twin, whose plant options (its own supply and chambers among them)
    replace the reading's hydraulics."""
    return SCENARIOS[name + "-real" if r.for_scenario(name).bench != "paper" else name]


def w0_path(r: Reading) -> Path:
    """The shipped W(0) file of a reading."""
    return shipped_weights_path().with_name(
        {"trained": "w0.npz", "fixed": "w0_fixed.npz", "incremental": "w0_incremental.npz"}[r.w0]
    )


def reading_controller(r: Reading, name: str, gains):
    """The controller of one run under reading ``r``."""
    w0 = None
    if name == "annc" and r.w0 != "trained":
        w0 = w0_path(r)
        if not w0.is_file():
            raise EhaarmError(f"the reading w0={r.w0} needs {w0}; reinstall ehaarm")
    ctrl = make_controller(
        name, w0=w0, gains=gains, leak_to=r.leak_to if name == "annc" else "zero"
    )
    if name == "tbc":  # the exact nominal model of this reading's arm
        model = NominalModel(
            arm=reading_plant(r).arm, actuator=ctrl.actuator, friction_at=r.tbc_friction
        )
        ctrl = eqx.tree_at(lambda c: c.model, ctrl, model)
    if name == "annc":
        scale = 1.0 / DEG if r.z2_units == "deg" else 1.0
        m = ctrl.model
        ctrl = set_gains(
            ctrl,
            {
                "Gamma": float(m.gamma) * scale,
                "eta": float(m.eta) / scale,
                "accel_tau": r.accel_tau,
            },
        )
    return ctrl


def _start(r: Reading, scenario, plant: Plant):
    """(q0 [deg], p0 [Pa]) of a run."""
    if r.start == "demand":
        return (np.asarray(scenario.demand()(0.0)) / DEG).tolist(), None
    lower = (
        np.asarray(plant.stops.lower)
        if plant.stops is not None
        else np.asarray([lo for lo, _ in JOINT_RANGE_DEG]) * DEG
    )
    if r.start == "rest":
        return (lower / DEG).tolist(), None
    q = jnp.asarray(lower)
    p0 = gravity(plant.arm, q) / (force_arm(plant.actuator, q) * plant.actuator.A_p)
    return (lower / DEG).tolist(), np.asarray(p0).tolist()


def reading_runs(r: Reading, *, t1, steady_from, bench_gains) -> list:
    """(label, key, arguments, job) of each of the study's runs under reading ``r``:
    ``key`` is the part of the reading that the run depends on (equal keys, equal runs),
    ``arguments`` the (positional, keyword) arguments of its :func:`ehaarm.run_scenario`, and
    ``job()`` runs it and returns (its scored trajectory, its status, its seconds)."""

    def arguments(rs, sc_name, ctrl, gset):
        sc = reading_scenario(rs, sc_name)
        base = reading_plant(rs)
        gains = bench_gains.get(ctrl) if gset == "bench" else None
        controller = reading_controller(rs, ctrl, gains)
        # IV-C's factor on the friction coefficient applies to the viscous one too
        scales = (
            {"viscous": sc.scales["mu"]} if rs.friction == "viscous" and "mu" in sc.scales else None
        )
        plant = sc.plant(scales, base=base)
        if ctrl == "annc" and rs.qddot == "exact":  # the upper bound: the plant's own qddot
            controller = eqx.tree_at(
                lambda c: c.model.oracle, controller, plant, is_leaf=lambda x: x is None
            )
        q0, p0 = _start(rs, sc, plant)
        return (sc, ctrl), {
            "controller": controller,
            "scales": scales,
            "t1": t1,
            "q0_deg": q0,
            "p0": p0,
            "steady_from": steady_from,
            "base_plant": base,
            "end_stops": base.stops is not None,
            "pressure_reading": "difference" if rs.bench == "real-difference" else None,
            # the sharpest friction tanh (0.01 rad/s) is stiff: up to ~3e4 1/s
            "solver": SolverOptions(max_steps=2_000_000),
        }

    def job(a, kw):
        res = run(*a, **kw)
        scored = scored_arrays(trajectory_arrays(res), kw["controller"], res, a[0])
        wall = res.wall_s + res.compile_s
        return scored, res.meta["status"], wall, res.compile_s, res.trace_s, res.loaded

    out = []
    for sc_name, ctrl, gset in COMPARISONS:
        rs = r.for_scenario(sc_name)
        label = f"{sc_name}_{ctrl}"
        a, kw = arguments(rs, sc_name, ctrl, gset)
        out.append((label, (label, rs.affects(ctrl)), (a, kw), functools.partial(job, a, kw)))
    return out


def _w0_training(r: Reading) -> dict | None:
    path = w0_path(r)
    return training_record(load_npz(path, "weights")[1]) if path.is_file() else None


# The files the readings study writes.
READINGS_FILES = ("readings.json", "READINGS.md")
"""The files :func:`readings_study` writes into its folder."""


def readings_study(out: Path, *, quick: bool = False, log=print, overwrite: bool = False) -> dict:
    """The readings study: every statement of the paper's claims re-scored under each
    reading of a choice the paper leaves open (the default, each alternative alone, and one
    combination declared in advance; docs/readings.md), written into the folder ``out`` as
    ``readings.json`` and ``READINGS.md``, with the shipped W(0) files and bench gains.
    ``quick``: 4 s horizons (verdicts then on t >= 2 s); ``log``: called with a line per
    finished run. A folder that holds files ehaarm did not write is refused before any work
    unless ``overwrite`` (:class:`~ehaarm.OutputFolder`); both files are written together,
    at the end. Returns the ``readings.json`` document."""
    out = Path(out)
    folder = OutputFolder(out, "reproduce", READINGS_FILES, overwrite=overwrite)
    t_start = time.perf_counter()
    t1, steady_from = horizon(quick)
    bench = {c: shipped_bench_gains(c) for c in BENCH_CONTROLLERS}
    readings = study_readings()
    for _, r in readings:  # every W(0) the study needs, before any work
        if r.w0 != "trained":
            reading_controller(r, "annc", None)
    runs = [
        (name, r, reading_runs(r, t1=t1, steady_from=steady_from, bench_gains=bench))
        for name, r in readings
    ]
    jobs: dict = {}  # key -> (reading, label, arguments, job): each distinct run once
    for name, _, rr in runs:
        for label, key, args, job in rr:
            jobs.setdefault(key, (name, label, args, job))
    keys = list(jobs)
    finished = []

    def done(i, result):
        finished.append(i)
        name, label, _, _ = jobs[keys[i]]
        log(
            f"[{len(finished):3d}/{len(keys)}] {name}: {label:20s} {result[1]:22s} ({result[2]:.1f} s)"
        )

    if (out / "READINGS.md").is_file():  # (said once every check has passed)
        log(f"note: {out} holds an earlier readings study; its files are replaced")
    log(f"{len(readings)} readings, {len(keys)} distinct runs on {run_threads()} thread(s)")
    programs = [program_key(*a, **kw) for _, _, (a, kw), _ in jobs.values()]
    results = run_many([j for *_, j in jobs.values()], programs=programs, on_done=done)
    results = dict(zip(keys, results))
    rows = []
    for name, r, rr in runs:
        trajs = {label: results[key][0] for label, key, *_ in rr}
        claims = score_claims(
            trajs, t1=t1, steady_from=steady_from, training=_w0_training(r), umax=20.0
        )
        rows.append({"name": name, "changed": r.changed(), "claims": [c.to_json() for c in claims]})
    elapsed = time.perf_counter() - t_start
    built = [res[3] for res in results.values() if res[3] > 0]
    doc = {
        "schema_version": 1,
        "command": "ehaarm reproduce --readings" + (" --quick" if quick else ""),
        "t1_s": t1,
        "steady_from_s": steady_from,
        "quick": quick,
        "declared_combination": DECLARED.changed(),
        "wall_s": elapsed,
        # the programs this process built, and the seconds spent building them (summed over
        # the runs' threads) and tracing and lowering them
        "programs": len(built),
        "compile_s": float(sum(built)),
        "trace_s": float(sum(res[4] for res in results.values())),
        "programs_loaded": int(sum(res[5] for res in results.values())),
        "readings": rows,
    }
    folder.record()
    write_all(
        {
            out / "readings.json": json_text(doc).encode(),
            out / "READINGS.md": render_readings(doc).encode(),
        }
    )
    log(
        f"wrote {out}/readings.json and READINGS.md ({len(rows)} readings) in {elapsed:.0f} s "
        f"({programs_text(doc['programs'], doc['compile_s'], doc['trace_s'], doc['programs_loaded'])})"
    )
    return doc


def _mark(v) -> str:
    return {True: "yes", False: "**no**", None: "n/a"}[v]


def render_readings(doc: dict) -> str:
    """The reading x statement table and, per claim, which readings move it."""
    rows = doc["readings"]
    default = rows[0]
    lines = ["# The readings study", ""]
    lines += [
        f"Generated by `{doc['command']}`: horizon {doc['t1_s']:g} s, steady state t >= "
        f"{doc['steady_from_s']:g} s, {len(rows)} readings in {doc['wall_s']:.0f} s"
        + (
            f" ({programs_text(doc['programs'], doc['compile_s'], doc.get('trace_s', 0.0), doc.get('programs_loaded', 0))}, summed over the "
            "runs, which overlap on threads)."
            if "programs" in doc
            else "."
        )
        + (
            " Quick mode checks the machinery only: its verdicts are not the study's."
            if doc["quick"]
            else ""
        ),
        "",
        "Each row changes one choice from the default (the first row), except the last: the "
        "combination declared in advance from the paper's text (docs/readings.md). A cell is "
        "the verdict of one statement (yes: holds, no: fails, n/a: not scorable).",
        "",
    ]
    for ci, claim in enumerate(default["claims"]):
        sts = claim["statements"]
        lines += [f"## Claim {claim['id']}: {claim['text']}", ""]
        for k, st in enumerate(sts, start=1):
            lines.append(f'- S{claim["id"]}.{k}: "{st["quote"]}"')
        lines += [""]
        head = ["reading", "reproduced"] + [f"S{claim['id']}.{k}" for k in range(1, len(sts) + 1)]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        moved = []
        for row in rows:
            c = row["claims"][ci]
            cells = [row["name"], _mark(c["reproduced"])] + [
                _mark(s["holds"]) for s in c["statements"]
            ]
            lines.append("| " + " | ".join(cells) + " |")
            if row is default:
                continue
            flips = [
                f"S{claim['id']}.{k} {_mark(a['holds'])} -> {_mark(b['holds'])}"
                for k, (a, b) in enumerate(zip(sts, c["statements"]), start=1)
                if a["holds"] != b["holds"]
            ]
            if flips or c["reproduced"] != claim["reproduced"]:
                verdict = (
                    f"verdict {_mark(claim['reproduced'])} -> {_mark(c['reproduced'])}; "
                    if c["reproduced"] != claim["reproduced"]
                    else ""
                )
                moved.append(f"{row['name']} ({verdict}{', '.join(flips)})")
        lines += [""]
        lines += [
            "Readings that move it: " + ("; ".join(moved) if moved else "none") + ".",
            "",
        ]
    return "\n".join(lines)
