"""A sweep's settings: everything that determines its numbers (recorded in ``sweep.json``)."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._control._controller import AbstractController
from ..._control._gains import (
    BENCH_CONTROLLERS,
    applicable_gains,
    bench_gains,
    bench_gains_path,
    set_gains,
)
from ..._errors import EhaarmError, SpecError, check_seed
from ..._errors import template_text as _text
from ..._io import shipped_weights_path
from ..._model import EndStops, Plant, Sensors, Valve, rod_limit
from ..._registry import LAW_REVISIONS, check_controller_name, checked_envelope, make_controller
from ..._simulate import (
    SCENARIOS,
    FastSolver,
    RunSpec,
    check_annc_only,
    check_delay_horizon,
    check_initial_state,
    check_pade_step,
    check_shared_fields,
    check_valve_step,
    default_step,
    get_scenario,
)
from ._sampling import MAX_SAMPLES, VarySpec

# ----------------------------------------------------------------------------- settings
# The most samples of one vmapped block.
MAX_BLOCK = 65_536
# Samples per vmapped block by default (SweepConfig.block None), per built-in controller, and
# for any other controller. Measured on one pinned core (sim-uncertain, ck45 at 1/1200 s,
# float32, scripts/bench_sweep.py's batch runner): a stage of the block program costs a fixed
# 2-4 us per block (its 70-odd fused loops, branches and copies, each dispatched on its own)
# plus a cost per sample (PID 56, TBC 49, ANNC 245 ns), so the plain laws run faster in large
# blocks (TBC: 78 ns per sample and stage at 128, 57 at 512), while the ANNC is fastest at 256
# (255 ns; 340 at 512, where its weights outgrow the core's cache). With the joints stacked
# by stack_rows (the cost per sample lower, the fixed part the same) 512 still gave the PID
# 10.5 against 20.0 ns and the TBC 40-44 against 70.
DEFAULT_BLOCKS = {"pid": 512, "tbc": 512, "annc": 256}
DEFAULT_BLOCK = 128
# The sensor noise's stream: fold_in(PRNGKey(seed), SENSOR_STREAM) is no sample's key.
SENSOR_STREAM = 2**32 - 1


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything that determines a sweep's numbers (recorded in ``sweep.json``)."""

    scenario: str = "sim-uncertain"
    # names of built-in controllers, AbstractController instances, or (label, instance)
    controllers: tuple = ("pid", "tbc", "annc")
    samples: int | np.integer = 1000
    seed: int | np.integer = 0
    vary: VarySpec = VarySpec()
    umax: float | None = None  # [mA]; None: the scenario's
    chunk: int | np.integer = 1024
    # samples per vmapped block on a device (see BatchRunner): one number for every
    # controller, {label: number}, or None (the default): each built-in controller its
    # DEFAULT_BLOCKS entry, any other DEFAULT_BLOCK, at most the samples (block_of)
    block: int | np.integer | dict | None = None
    t1: float | None = None  # [s]; None: the scenario's
    # the fixed-step engine; its dt None (the default): the step the runs need (1/1200 s, or
    # 1/4800 s under continuous control with a supply, finer behind a fast valve:
    # ehaarm._simulate.default_step)
    solver: FastSolver = FastSolver(dt=None)
    # the ANNC's W(0) file (None: the shipped one), kept by its absolute path
    w0: str | None = None
    # named gains (a gains file's "gains") for every controller, or "bench": each built-in
    # TBC and ANNC its shipped bench set (ehaarm.bench_gains_path)
    gains: dict | str | None = None
    end_stops: bool = True  # the joints' end stops in the simulated plant
    supply_bar: float | None = None  # the valve's supply pressure (Hydraulics); None: (2)-(3)
    supply_rise: float = 0.0  # [s] its build-up from 0 (Hydraulics.rise)
    # [mm] the cylinders' rod: the two chamber pressures (Hydraulics.rod); None: the
    # scenario's (none but for the -real ones), 0: no chambers
    rod_mm: float | None = None
    # [s] transport delay of the valve command (Plant.delay; a Padé approximation under
    # continuous control); None: the scenario's (0 but for the -real ones)
    delay: float | None = None
    valve_hz: float | None = None  # the servo valve's dynamics (Valve)
    valve_zeta: float = 0.7
    # the sensors of a sampled law (Sensors): noise [deg, bar], encoder counts per revolution;
    # sample i's noise is drawn from fold_in(fold_in(PRNGKey(seed), SENSOR_STREAM), i)
    # (None: the scenario's own, none but on the -real ones; each replaces only its part)
    noise_deg: float | None = None
    noise_bar: float | None = None
    encoder_counts: float | None = None

    def __post_init__(self):
        # (plain Python: JAX must not start before a multi-process sweep's
        # jax.distributed.initialize)
        for name, kind, what in (("vary", VarySpec, "an ehaarm.sweep.VarySpec"),
                                 ("solver", FastSolver, "an ehaarm.sweep.FastSolver")):  # fmt: skip
            if not isinstance(getattr(self, name), kind):
                raise SpecError(
                    name, f"{{{name}}} must be {what}, got {_text(repr(getattr(self, name)))}"
                )
        check_shared_fields(self.end_stops, self.w0, self.gains, bench=True)
        if self.w0 is not None:  # (recorded so that a replay or resume elsewhere finds it)
            object.__setattr__(self, "w0", os.path.abspath(os.fspath(self.w0)))
        varied = set(self.vary.names)
        sc = SCENARIOS.get(self.scenario)
        if sc is not None and sc.sample_period is None:  # (a sweep's scenario sets the mode)
            names = ("noise_deg", "noise_bar", "encoder_counts")
            given = [n for n in names if getattr(self, n) is not None]
            if set(names) & varied or given:
                raise SpecError(
                    given[0] if given else "vary", f"{{{given[0] if given else 'vary'}}}: "
                    "sensor noise and encoder quantisation need sampled control: "
                    f"{_text(self.scenario)} runs continuous control"
                )  # fmt: skip
        hz_range = self._valve_range()
        continuous = sc is not None and sc.sample_period is None
        if self.solver.dt is None:  # the step the runs need (for the fastest valve varied)
            supply = self.supply_bar is not None or (sc is not None and "supply_bar" in sc.options)
            step = default_step(continuous, supply, hz_range)
            object.__setattr__(self, "solver", dataclasses.replace(self.solver, dt=step))
        if continuous and "valve_hz" in varied:  # (before the spec's placeholder 100 Hz)
            try:
                check_valve_step(hz_range, self.solver.dt, self.solver.save_dt,
                                 f"{{vary}} valve_hz's HI = {hz_range:g} Hz")  # fmt: skip
            except EhaarmError as err:
                raise SpecError("vary", str(err)) from None
        spec = self.spec  # the run every sample makes: its fields are checked there
        # the values a sample's varied options take: whole periods of a delay under sampled
        # control, whole counts of an encoder (each drawn and recorded on its grid)
        quanta = tuple(
            (spec.period or 0.0) if n == "delay" else 1.0 if n == "encoder_counts" else 0.0
            for n in self.vary.names
        )
        if any(quanta) and self.vary.quanta != quanta:
            object.__setattr__(self, "vary", dataclasses.replace(self.vary, quanta=quanta))
        own = spec.scenario_obj.options
        supply = self.supply_bar is not None or "supply_bar" in own
        if "rod_mm" in varied:
            if not supply:
                raise SpecError(
                    "vary", "{vary} rod_mm sets the chambers' rod: give a supply with "
                    "{supply_bar} (e.g. 50, with rod_mm=12:20)"
                )  # fmt: skip
            if self.rod_mm is not None:
                raise SpecError(
                    "rod_mm", "{vary} rod_mm sets the rod per sample: leave out {rod_mm}"
                )
            largest, bore = rod_limit()
            for end in (self.vary.lo, self.vary.hi):  # (LO > 0: the sampling checks it)
                rod = end[self.vary.names.index("rod_mm")]
                if not rod <= largest:
                    raise SpecError(
                        "vary", f"{{vary}} rod_mm: {rod:g} mm is more than the largest rod "
                        f"({{rod_mm}} {largest:.1f} mm for the {bore:.1f} mm bore)"
                    )  # fmt: skip
        for name, what in (("supply", "scales the supply pressure: give it a value"),
                           ("supply_rise", "builds up a supply pressure: give it")):  # fmt: skip
            if name in varied and not supply:
                raise SpecError("vary", f"{{vary}} {name} {what} with {{supply_bar}} (e.g. 50)")
        if "valve_zeta" in varied and self.valve_hz is None and "valve_hz" not in varied:
            raise SpecError(
                "vary", "{vary} valve_zeta damps the servo valve's dynamics: give their "
                "frequency with {valve_hz} (e.g. 100), or vary valve_hz too"
            )  # fmt: skip
        if "delay" in varied:
            if self.delay:
                raise SpecError(
                    "delay", "{vary} delay sets the delay per sample: leave out {delay} (or fix "
                    "the delay with {delay} and do not vary it)"
                )  # fmt: skip
            lo = self.vary.lo[self.vary.names.index("delay")]
            hi = self.vary.hi[self.vary.names.index("delay")]
            try:
                if spec.period is None:  # the fixed step must resolve the Padé state
                    check_pade_step(lo, self.solver.dt, save_dt=self.solver.save_dt,
                                    what=f"{{vary}} delay's LO = {lo:g} s")  # fmt: skip
                check_delay_horizon(hi, spec.horizon, "{vary} delay's HI")
            except EhaarmError as err:
                raise SpecError("vary", str(err)) from None
        if isinstance(self.controllers, str):
            raise SpecError(
                "controllers", f"{{controllers}} must be a sequence of controllers, got the "
                f"string {_text(repr(self.controllers))}: write ({_text(repr(self.controllers))},)"
            )  # fmt: skip
        if not self.controllers:
            raise SpecError("controllers", "name at least one controller ({controllers})")
        for c in self.controllers:
            if isinstance(c, str):
                try:
                    check_controller_name(c)
                except EhaarmError as err:
                    raise SpecError("controllers", "{controllers}: " + _text(err)) from None
        check_annc_only(*self.controllers, w0=self.w0)
        labels = self.labels
        if len(set(labels)) != len(labels):
            raise SpecError(
                "controllers", f"a controller is named twice: {_text(','.join(labels))} (give "
                "instances of one class distinct labels as (label, controller) pairs)"
            )  # fmt: skip
        for name in ("samples", "chunk"):
            object.__setattr__(self, name, _positive_int(getattr(self, name), name))
        if isinstance(self.block, dict):
            if set(self.block) != set(labels):
                raise SpecError(
                    "block", f"{{block}} names the controllers {_text(','.join(map(str, self.block)))}, "
                    f"not {_text(','.join(labels))}: give one block per controller, or one number"
                )  # fmt: skip
            object.__setattr__(
                self, "block", {k: _positive_int(self.block[k], "block", MAX_BLOCK) for k in labels}
            )
        elif self.block is not None:
            object.__setattr__(self, "block", _positive_int(self.block, "block", MAX_BLOCK))
        object.__setattr__(self, "seed", check_seed(self.seed, "seed"))
        want = self.vary.design_samples
        if want is not None and self.samples != want:
            raise SpecError(
                "samples", f"a Sobol design of {self.vary.base_samples} base samples and "
                f"{len(self.vary.names)} parameters has {want} samples, not {self.samples}"
            )  # fmt: skip
        if self.samples > MAX_SAMPLES:
            raise SpecError(
                "samples", f"{{samples}} {self.samples} is more than {MAX_SAMPLES} (sample "
                "indices are 31-bit keys); split the study into sweeps with different {seed}"
            )  # fmt: skip

    @property
    def spec(self) -> RunSpec:
        """The run each sample makes, as a :class:`ehaarm.RunSpec` (checked when made): the
        scenario, horizon, saturation, end stops, plant options and the fixed-step engine."""
        return RunSpec(
            scenario=self.scenario,
            t1=self.t1,
            umax=self.umax,
            save_dt=self.solver.save_dt,
            end_stops=self.end_stops,
            w0=self.w0,
            supply_bar=self.supply_bar,
            supply_rise=self.supply_rise,
            rod_mm=self.rod_mm,
            delay=self.delay,
            # (a varied frequency: the nominal plant's placeholder, 100 Hz)
            valve_hz=100.0 if self.valve_hz is None and self.has_valve else self.valve_hz,
            valve_zeta=self.valve_zeta if self.has_valve or self.valve_zeta != 0.7 else None,
            noise_deg=self.noise_deg,
            noise_bar=self.noise_bar,
            encoder_counts=self.encoder_counts,
            engine="fixed",
            dt=self.solver.dt,
        )

    @property
    def labels(self) -> tuple[str, ...]:
        """The controllers' names: a built-in's name, the label of a (label, controller)
        pair, or an instance's class name in lower case."""
        return tuple(_label(c) for c in self.controllers)

    def block_of(self, label: str) -> int:
        """Samples per vmapped block of controller ``label``: ``block`` if one number, its
        entry if a mapping, else (None) the built-in controller's :data:`DEFAULT_BLOCKS`
        entry or :data:`DEFAULT_BLOCK`, at most ``samples``."""
        if isinstance(self.block, dict):
            return self.block[label]
        if self.block is not None:
            return self.block
        given = self.controllers[self.labels.index(label)]
        own = DEFAULT_BLOCKS.get(given) if isinstance(given, str) else None
        return min(DEFAULT_BLOCK if own is None else own, self.samples)

    def controller(self, label: str):
        """The controller of ``label``: a built-in one is built with this sweep's W(0) and
        gains; a user's instance is returned as given."""

        given = self.controllers[self.labels.index(label)]
        c = given
        if isinstance(c, str):
            c = make_controller(c, w0=self.w0)
        elif isinstance(c, tuple):
            c = c[1]
        if self.gains == "bench":  # a built-in TBC or ANNC: its own shipped set
            own = bench_gains(given) if isinstance(given, str) else None
            c = c if own is None else set_gains(c, own)
        elif self.gains and applicable_gains(c, self.gains):
            c = set_gains(c, self.gains, shared=True)
        return checked_envelope(c)

    def check_controllers(self) -> None:
        """Build every controller of the sweep (its W(0), gains and envelope checked) and check
        that the scenario's start lies inside each envelope, before any work."""
        sc = self.scenario_obj
        for label in self.labels:
            c = self.controller(label)
            if getattr(c, "uses_ppc", False):
                check_initial_state(c.ppc, sc.demand(), sc.q0())

    def gains_note(self) -> str | None:
        """Refuse a gains set that no controller of the sweep takes; a note naming the
        controllers that take none of it (they run with their own gains), or None."""
        if not self.gains or self.gains == "bench":
            return None

        none = [lb for lb in self.labels if not applicable_gains(self.controller(lb), self.gains)]
        if len(none) == len(self.labels):
            raise EhaarmError(
                f"none of the gains given ({', '.join(self.gains)}) is a gain of "
                f"{', '.join(self.labels)}; give a gains file for these controllers"
            )
        if none:
            return (
                f"note: {', '.join(none)} take{'s' if len(none) == 1 else ''} none of the "
                f"gains given ({', '.join(self.gains)}) and run{'s' if len(none) == 1 else ''} "
                f"with {'its' if len(none) == 1 else 'their'} own"
            )
        return None

    @property
    def scenario_obj(self):

        return get_scenario(self.scenario)

    @property
    def horizon(self) -> float:
        return self.spec.horizon

    @property
    def saturation(self) -> float:
        return self.spec.saturation

    @property
    def n_chunks(self) -> int:
        return -(-self.samples // self.chunk)

    def chunk_indices(self, k: int) -> np.ndarray:
        return np.arange(k * self.chunk, min((k + 1) * self.chunk, self.samples))

    def to_dict(self) -> dict:

        # the built-in laws revised since the first (only those, so that a sweep of a law
        # that never changed still matches its settings)
        revised = {
            c: LAW_REVISIONS[c]
            for c in self.controllers
            if isinstance(c, str) and LAW_REVISIONS[c] > 1
        }
        return {
            "scenario": self.scenario,
            "controllers": [_controller_record(c) for c in self.controllers],
            **({"law_revisions": revised} if revised else {}),
            "samples": self.samples,
            "seed": self.seed,
            "vary": self.vary.to_dict(),
            "umax_mA": self.saturation,
            "chunk": self.chunk,
            # (None: the blocks it resolves to, so that a later default changes no record)
            "block": (
                self.block
                if isinstance(self.block, int)
                else {k: self.block_of(k) for k in self.labels}
            ),
            "t1_s": self.horizon,
            "solver": dataclasses.asdict(self.solver),
            "w0": self.w0,
            # the contents, not the path, decide the ANNC's numbers
            "w0_sha256": self._w0_digest(),
            "gains": self.gains,
            **({"bench_gains_sha256": self._bench_digests()} if self.gains == "bench" else {}),
            "end_stops": self.end_stops,
            # only when set, so that the settings of a sweep made before it existed still match
            **({} if self.supply_bar is None else {"supply_bar": self.supply_bar}),
            **({"supply_rise_s": self.supply_rise} if self.supply_rise else {}),
            **({} if self.rod_mm is None else {"rod_mm": self.rod_mm}),
            **({"delay_s": self.delay} if self._delay_recorded() else {}),
            **(
                {"valve_hz": self.valve_hz, "valve_zeta": self.valve_zeta}
                if self.valve_hz is not None
                else {}
            ),
            **(
                {
                    "noise_deg": self.noise_deg,
                    "noise_bar": self.noise_bar,
                    "encoder_counts": self.encoder_counts,
                }
                if self.has_sensors
                else {}
            ),
        }

    @property
    def has_sensors(self) -> bool:
        varied = {"noise_deg", "noise_bar", "encoder_counts"} & set(self.vary.names)
        given = (self.noise_deg, self.noise_bar, self.encoder_counts)
        return any(v is not None for v in given) or bool(varied)

    def _valve_range(self) -> float | None:
        """The fastest valve the runs have [Hz]: a varied valve_hz's HI (or the nominal
        plant's placeholder, 100 Hz, if faster), else the given or the scenario's frequency
        (None: the static valve)."""
        if "valve_hz" in self.vary.names:
            return max(100.0, float(self.vary.hi[self.vary.names.index("valve_hz")]))
        return self.valve_hz if self.valve_hz is not None or not self.has_valve else 100.0

    @property
    def has_valve(self) -> bool:
        return self.valve_hz is not None or bool({"valve_hz", "valve_zeta"} & set(self.vary.names))

    def _bench_digests(self) -> dict:
        """The SHA-256 of each shipped bench set the sweep's built-in controllers use."""

        return {
            c: hashlib.sha256(bench_gains_path(c).read_bytes()).hexdigest()
            for c in BENCH_CONTROLLERS
            if c in self.controllers
        }

    def _w0_digest(self) -> str | None:

        if "annc" not in self.controllers:
            return None
        path = Path(self.w0) if self.w0 is not None else shipped_weights_path()
        return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None

    def nominal_plant(self) -> Plant:
        """The nominal plant the samples' factors multiply (with or without end stops), with
        the plant options set here or, where not, the scenario's own (the -real benches'),
        the sensors keyed from the sweep's seed."""

        sc = get_scenario(self.scenario)
        own = sc.plant_options()
        spec = self.spec
        if "rod_mm" in self.vary.names:  # (a placeholder: each sample sets its own)
            spec = dataclasses.replace(spec, rod_mm=self.vary.hi[self.vary.names.index("rod_mm")])
        # each option replaces its part of the scenario's (a rise alone builds up its supply)
        hyd = spec.hydraulics()
        valve = None
        if self.has_valve:  # (a varied valve_hz replaces the value per sample)
            valve = Valve(hz=self.valve_hz or 100.0, zeta=self.valve_zeta)
        sensors = own.get("sensors")
        if self.has_sensors:  # each sensor option replaces its part of the scenario's
            base = sensors if sensors is not None else Sensors()
            sensors = base.with_options(self.noise_deg, self.noise_bar, self.encoder_counts)
        if sensors is not None:  # keyed from the sweep's seed
            key = jax.random.fold_in(jax.random.PRNGKey(self.seed), SENSOR_STREAM)
            sensors = dataclasses.replace(sensors, key=jax.random.key_data(key))
        return Plant(
            stops=EndStops() if self.end_stops else None,
            hydraulics=own.get("hydraulics") if hyd is None else hyd,
            valve=own.get("valve") if valve is None else valve,
            sensors=sensors,
            **self._delay(own.get("delay", 0.0), sc.sample_period),
        )

    def _delay_recorded(self) -> bool:
        """Whether sweep.json records the delay: a nonzero one, or 0 in place of a -real
        scenario's own (a sweep made before the option existed records none)."""

        if self.delay is None:
            return False
        return bool(self.delay) or bool(get_scenario(self.scenario).options.get("delay"))

    def _delay(self, own: float, period: float | None) -> dict:
        """The Plant's delay fields: the sweep's or the scenario's delay or, with --vary
        delay, a buffer of the range's whole periods (its HI rounded up; under continuous
        control the range's HI) and the varied delay (per sample, set from the sample's
        value)."""
        if "delay" not in self.vary.names:
            return {"delay": float(own if self.delay is None else self.delay)}
        hi = self.vary.hi[self.vary.names.index("delay")]
        buffer = hi if period is None else math.ceil(hi / period - 1e-9) * period
        return {"delay": buffer, "delay_varied": jnp.asarray(buffer)}


def _positive_int(v, name: str, most: int | None = None) -> int:
    """A positive whole number of field ``name`` (at most ``most``) as an int (a NumPy
    integer as the int it is)."""
    if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 1):
        raise SpecError(name, f"{{{name}}} must be a positive integer, got {_text(repr(v))}")
    if most is not None and v > most:
        raise SpecError(
            name, f"{{{name}}} {v} is more than {most} samples (a block's rollouts run at "
            f"once, and its memory grows with it; {DEFAULT_BLOCK} to 512 are the defaults)"
        )  # fmt: skip
    return int(v)


def _label(c) -> str:

    if isinstance(c, str):
        return c
    if isinstance(c, tuple) and len(c) == 2 and isinstance(c[0], str):
        label, c = c
    else:
        label = type(c).__name__.lower()
    if not isinstance(c, AbstractController):
        raise EhaarmError(
            f"a sweep's controller must be a name, an AbstractController or a (label, "
            f"controller) pair, got {type(c).__name__}"
        )
    if not label or "/" in label or label.startswith("."):
        raise EhaarmError(f"controller label {label!r} cannot name a file")
    return label


def controller_digest(controller) -> str:
    """A digest of a controller's structure (its classes and static fields) and of every
    array it holds: two controllers with equal digests compute the same rollouts."""

    leaves, treedef = jax.tree_util.tree_flatten(controller)
    h = hashlib.sha256(str(treedef).encode())
    for x in leaves:
        if eqx.is_array_like(x):
            a = np.asarray(x)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
        else:
            h.update(repr(x).encode())
    return h.hexdigest()


def _controller_record(c):
    """How sweep.json records a controller: a built-in's name, or a user's instance by its
    label, class and digest."""
    if isinstance(c, str):
        return c
    ctrl = c[1] if isinstance(c, tuple) else c
    cls = type(ctrl)
    return {
        "label": _label(c),
        "type": f"{cls.__module__}.{cls.__qualname__}",
        "digest": controller_digest(ctrl),
    }
