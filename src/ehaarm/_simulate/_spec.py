"""A run's specification (:class:`RunSpec`): the scenario, the controller, the plant's options
beyond the paper, the horizon, the control mode, the engine and its step, checked once when
it is made. ``simulate`` and scenario runs, ``reproduce``, the readings study, the tuner's
problem and a sweep's settings all describe their run with it.

Its errors are :class:`SpecError`: the field at fault (``error.field``) and a message that
names it. The command line names its option in place of the field (``SpecError.render``)."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._control._gains import check_gain_values
from .._errors import EhaarmError, SpecError, check_input_file, check_seed
from .._errors import template_text as _text
from .._model import (
    PRESSURE_READINGS,
    Hydraulics,
    Plant,
    Sensors,
    Valve,
    check_scale,
    joint_range_error,
    rod_limit,
)
from .._registry import check_controller_name
from .._units import BAR, DEG, MM
from ._engines import ENGINES
from ._fast_loop import CYLINDER_STEP, default_step
from ._link import check_delay_horizon, check_pade_step, check_valve_step
from ._rollout import whole_steps
from ._scenarios import STEADY_FROM_S, Scenario, check_initial_state, get_scenario

# The saved grid lives in memory (the ANNC's 125 weights at every saved time among it).
MAX_SAVED = 200_000
"""The most saved times of one run (t1 / save_dt)."""
# A fixed-step rollout takes about 1 us a step on one core and a sampled one about 50 us a
# sample period (the law and the hold): 10^7 of either is minutes per run.
MAX_STEPS = 10_000_000
"""The most fixed steps (t1 / dt) and the most sample periods (t1 / sample_period) of one
run."""

Num = float | int | np.floating | np.integer | jax.Array
"""A number field of a run's specification (checked and kept as a float)."""

SENSOR_OPTIONS = ("noise_deg", "noise_bar", "encoder_counts")
"""The fields of a run's sensors (:class:`ehaarm.Sensors`), each replacing its own part of a
scenario's own sensors."""
PLANT_OPTIONS = (
    "supply_bar",
    "supply_rise",
    "rod_mm",
    "valve_hz",
    "valve_zeta",
    "delay",
    *SENSOR_OPTIONS,
)
"""The fields of the plant's options beyond the paper (None: the scenario's own)."""
LEAK_CHOICES = ("zero", "prior")


def _number(field: str, v, optional: bool = True):
    """``v`` as a float (None where ``optional``); a SpecError for text, booleans and
    non-numbers."""
    if v is None and optional:
        return None
    if isinstance(v, (bool, str, bytes)) or not np.ndim(v) == 0:
        raise SpecError(field, f"{{{field}}} must be a number, got {_text(repr(v))}")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise SpecError(field, f"{{{field}}} must be a number, got {_text(repr(v))}") from None


# The adaptive solver's steps per radian of the valve's omega over the run under continuous
# control (tolerances 1e-6, float64, 5 s): 0.5-1 where the loop is well damped (sim-tbc's TBC
# behind 300 Hz and 1 kHz), 6-17 where the spool rings against the saturation (sim-uncertain's
# TBC behind 200 and 100 Hz); the budget allows 20. (In float32 the rounding of t alone
# takes 25 and more.)
VALVE_STEPS_PER_RAD = 20


def _grid(field: str, fn, *args, **kw):
    """``fn(*args)`` (a time grid's check), its error as the SpecError of ``field``."""
    try:
        return fn(*args, **kw)
    except SpecError:
        raise
    except EhaarmError as err:
        raise SpecError(field, str(err)) from None


def check_shared_fields(end_stops, w0, gains, *, bench: bool = False) -> None:
    """The fields a run and a sweep share, by type: ``end_stops`` a bool, ``w0`` a file's path
    (or None), ``gains`` a mapping of positive numbers or pairs of them (or None; with
    ``bench``, also "bench": the shipped sets)."""
    if not isinstance(end_stops, (bool, np.bool_)):
        raise SpecError(
            "end_stops", f"{{end_stops}} must be True or False, got {_text(repr(end_stops))}"
        )
    if w0 is not None and not isinstance(w0, (str, os.PathLike)):
        raise SpecError("w0", f"{{w0}} must be a file's path, got {_text(repr(w0))}")
    if gains is not None and not (bench and gains == "bench"):
        try:
            check_gain_values(dict(gains) if isinstance(gains, Mapping) else gains)
        except EhaarmError as err:
            raise SpecError("gains", "{gains}: " + _text(err)) from None


def check_annc_only(*controllers, w0=None, leak_to: str = "zero") -> None:
    """Refuse the ANNC's own settings (its W(0) file, a leakage target other than zero) for
    a run of built-in controllers without the ANNC: they would change nothing. A controller
    given as an instance (None, or not a name) may be an ANNC, so it is not checked."""
    names = [c for c in controllers if isinstance(c, str) or c is None]
    if None in names or len(names) < len(controllers) or "annc" in names:
        return
    which = ", ".join(names) + (" has" if len(names) == 1 else " have")
    if w0 is not None:
        raise SpecError("w0", f"{{w0}} is the ANNC's W(0), and {which} no networks: drop it, "
                        "or run the annc")  # fmt: skip
    if leak_to != "zero":
        raise SpecError("leak_to", f"{{leak_to}} sets the ANNC's leakage, and {which} none: "
                        "drop it, or run the annc")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What determines one run, checked when it is made (a :class:`SpecError` names the
    field at fault). ``None`` takes the scenario's value; the plant's options
    (:data:`PLANT_OPTIONS`) replace only their own part of a scenario's own (the -real
    benches').

    Attributes:
        scenario: a scenario's name (:data:`ehaarm.SCENARIOS`) or a :class:`Scenario`.
        controller: a built-in controller's name (pid, tbc, annc), or None where the caller
            gives an instance.
        gains: named gains for the built-in controller (None: its own).
        w0: the ANNC's W(0) file (None: the shipped one).
        leak_to: the ANNC's leakage target in (29): "zero" (as printed) or "prior" (W(0)).
        t1: horizon [s].
        umax: current saturation [mA] (inf: none).
        sample_period: the zero-order hold's period [s]; None: continuous control;
            "scenario": the scenario's.
        save_dt: spacing of the saved grid [s]; under sampled control a multiple of the period.
        steady_from: start of the steady window of the metrics [s].
        q0_deg: initial joint angles [deg] (None: the scenario's start).
        end_stops: the joints' end stops in the simulated plant.
        scales: factors on plant parameters (``ehaarm.scale_plant``), times the scenario's
            (None: none).
        supply_bar: the valve's supply pressure [bar] (:class:`ehaarm.Hydraulics`).
        supply_rise: its build-up time from 0 [s].
        rod_mm: the cylinders' rod diameter [mm]: the two chamber pressures (0: none).
        valve_hz, valve_zeta: the servo valve's natural frequency [Hz] and damping
            (:class:`ehaarm.Valve`; under continuous control a state of the solver).
        delay: transport delay of the valve command [s] (whole periods under sampled
            control, a Padé state under continuous control).
        noise_deg, noise_bar, encoder_counts: the sensors (:class:`ehaarm.Sensors`; sampled
            control only): noise standard deviations [deg, bar], counts per revolution.
        sensor_seed: the noise's seed, in [0, 2^32).
        engine: "adaptive" (diffrax) or "fixed" (the sweep's fixed-step loop).
        pressure_reading: what the law reads as the load pressure of single-rod cylinders
            (``Hydraulics.reading``): "force" (p_a - alpha p_b, the default) or
            "difference" (the transducers' p_a - p_b, as the paper plots it); None: "force".
        dt: the fixed step [s] (engine "fixed": default ``default_step``'s, 1/1200 s, or
            1/4800 s under continuous control with a supply, halved under continuous
            control until it resolves a valve's spool; "adaptive": None for adaptive steps).
    """

    scenario: str | Scenario = "sim-tbc"
    controller: str | None = None
    gains: Mapping | None = None
    w0: str | os.PathLike | None = None
    leak_to: str = "zero"
    t1: Num | None = None
    umax: Num | None = None
    sample_period: Num | str | None = "scenario"
    save_dt: Num = 0.01
    steady_from: Num = STEADY_FROM_S
    q0_deg: Sequence[float] | np.ndarray | jax.Array | None = None
    end_stops: bool = True
    scales: Mapping | None = dataclasses.field(default_factory=dict)
    supply_bar: Num | None = None
    supply_rise: Num | None = None
    rod_mm: Num | None = None
    valve_hz: Num | None = None
    valve_zeta: Num | None = None
    delay: Num | None = None
    noise_deg: Num | None = None
    noise_bar: Num | None = None
    encoder_counts: Num | None = None
    sensor_seed: int | np.integer = 0
    engine: str = "adaptive"
    dt: Num | None = None
    pressure_reading: str | None = None

    def __post_init__(self):
        self._check_names()
        self._check_numbers()
        self._check_plant_options()
        self._check_grids()

    # ------------------------------------------------------------------ the checks
    def _set(self, name, value):
        object.__setattr__(self, name, value)

    def _check_names(self):
        if isinstance(self.scenario, str):
            try:
                get_scenario(self.scenario)
            except EhaarmError as err:
                raise SpecError("scenario", "{scenario}: " + _text(err)) from None
        elif not isinstance(self.scenario, Scenario):
            raise SpecError("scenario", "{scenario} must be a scenario's name or a Scenario")
        if self.controller is not None:
            try:
                check_controller_name(self.controller)
            except EhaarmError as err:
                raise SpecError("controller", "{controller}: " + _text(err)) from None
        if self.leak_to not in LEAK_CHOICES:
            raise SpecError(
                "leak_to", f"{{leak_to}} must be one of {', '.join(LEAK_CHOICES)}, got "
                f"{_text(repr(self.leak_to))}"
            )  # fmt: skip
        if self.engine not in ENGINES:
            raise SpecError(
                "engine", f"{{engine}} must be one of {', '.join(ENGINES)}, got "
                f"{_text(repr(self.engine))}"
            )  # fmt: skip
        check_shared_fields(self.end_stops, self.w0, self.gains)
        if self.w0 is not None:
            try:
                check_input_file(self.w0, "W(0) file")
            except EhaarmError as err:
                raise SpecError("w0", "{w0}: " + _text(err)) from None
        check_annc_only(self.controller, w0=self.w0, leak_to=self.leak_to)
        if self.scales is None:
            self._set("scales", {})
        if not isinstance(self.scales, Mapping):
            raise SpecError("scales", "{scales} must map plant parameters to factors")
        for name, factor in self.scales.items():
            try:
                check_scale(name, _number("scales", factor, optional=False))
            except SpecError:
                raise
            except EhaarmError as err:
                raise SpecError("scales", "{scales}: " + _text(err)) from None
        check_seed(self.sensor_seed, "sensor_seed")

    def _check_numbers(self):
        for name in ("t1", "umax", "save_dt", "steady_from", "dt", *PLANT_OPTIONS):
            self._set(name, _number(name, getattr(self, name), optional=name != "save_dt"))
        if self.sample_period != "scenario":
            self._set("sample_period", _number("sample_period", self.sample_period))
        if self.t1 is not None and not (self.t1 > 0 and math.isfinite(self.t1)):
            raise SpecError("t1", f"{{t1}} must be a positive number of seconds, got {self.t1}")
        if self.umax is not None and (math.isnan(self.umax) or self.umax < 0):
            raise SpecError("umax", f"{{umax}} must be >= 0 mA (or inf), got {self.umax}")
        p = self.sample_period
        if p not in ("scenario", None) and not (p > 0 and math.isfinite(p)):
            raise SpecError(
                "sample_period",
                f"{{sample_period}} must be a positive number of seconds (or none: continuous "
                f"control), got {p}",
            )
        if not (self.save_dt > 0 and math.isfinite(self.save_dt)):
            raise SpecError(
                "save_dt", f"{{save_dt}} must be a positive number of seconds, got {self.save_dt}"
            )
        if not (self.steady_from >= 0 and math.isfinite(self.steady_from)):
            raise SpecError(
                "steady_from", f"{{steady_from}} must be a time >= 0 s, got {self.steady_from}"
            )
        if self.dt is not None and not (self.dt > 0 and math.isfinite(self.dt)):
            raise SpecError("dt", f"{{dt}} must be a positive number of seconds, got {self.dt}")
        if self.q0_deg is not None:
            try:
                q0 = tuple(float(x) for x in self.q0_deg)
            except (TypeError, ValueError):
                q0 = ()
            if len(q0) != 2 or not all(math.isfinite(x) for x in q0):
                raise SpecError(
                    "q0_deg",
                    "{q0_deg} must be two finite angles in deg, got "
                    + _text(" ".join(str(np.asarray(self.q0_deg, dtype=object).tolist()).split())),
                )
            self._set("q0_deg", q0)

    def _check_plant_options(self):
        own = self.scenario_obj.options
        bar, rise, rod = self.supply_bar, self.supply_rise, self.rod_mm
        reading = self.pressure_reading
        if reading is not None and reading not in PRESSURE_READINGS:
            raise SpecError(
                "pressure_reading",
                f"{{pressure_reading}} must be one of {', '.join(PRESSURE_READINGS)}, got "
                f"{_text(repr(reading))}",
            )
        if reading == "difference" and not (own.get("rod_mm") if rod is None else rod):
            raise SpecError(
                "pressure_reading",
                "{pressure_reading} difference reads the two chamber pressures of single-rod "
                "cylinders: give them a rod with {rod_mm} (e.g. 16, with {supply_bar}), or "
                "use a -real scenario, which has one",
            )
        if bar is not None and not (bar > 0 and math.isfinite(bar)):
            raise SpecError(
                "supply_bar", f"{{supply_bar}} must be a positive number of bar, got {bar}"
            )
        if rise is not None and not (rise >= 0 and math.isfinite(rise)):
            raise SpecError(
                "supply_rise", f"{{supply_rise}} must be a number of seconds >= 0, got {rise}"
            )
        if rise and bar is None and "supply_bar" not in own:
            raise SpecError(
                "supply_rise",
                "{supply_rise} builds up a supply pressure: give it with {supply_bar} (e.g. "
                "50, the bench's), or use a -real scenario, which has one",
            )
        if rod is not None:
            largest, bore = rod_limit()
            if not 0 <= rod <= largest:
                raise SpecError(
                    "rod_mm",
                    f"{{rod_mm}} must be a rod diameter in [0, {largest:.1f}] mm (an annulus of "
                    f"at least {1 - (largest / bore) ** 2:.2g} of the {bore:.1f} mm bore's area, "
                    f"the bore from A_p; 0: the symmetric load-pressure model), got {rod}",
                )
            if bar is None and "supply_bar" not in own:
                raise SpecError(
                    "rod_mm",
                    "{rod_mm} models the two chambers between the supply and the tank: give a "
                    "supply pressure with {supply_bar} (e.g. 50, the bench's), or use a -real "
                    "scenario, which has one",
                )
        if "supply" in self.scales and bar is None and "supply_bar" not in own:
            raise SpecError(
                "scales",
                "{scales} supply scales the supply pressure: give the plant one with "
                "{supply_bar} (e.g. 50), or use a -real scenario, which has one",
            )
        hz, zeta = self.valve_hz, self.valve_zeta
        if hz is not None and not (hz > 0 and math.isfinite(hz)):
            raise SpecError("valve_hz", f"{{valve_hz}} must be a positive number of Hz, got {hz}")
        if zeta is not None and not (zeta > 0 and math.isfinite(zeta)):
            raise SpecError(
                "valve_zeta", f"{{valve_zeta}} must be a positive damping ratio, got {zeta}"
            )
        if zeta is not None and hz is None and "valve_hz" not in own:
            raise SpecError(
                "valve_zeta",
                "{valve_zeta} damps the servo valve's dynamics: give their frequency with "
                "{valve_hz} (e.g. 100)",
            )
        for name in ("noise_deg", "noise_bar"):
            v = getattr(self, name)
            if v is not None and not (v >= 0 and math.isfinite(v)):
                raise SpecError(name, f"{{{name}}} must be a standard deviation >= 0, got {v}")
        c = self.encoder_counts
        if c is not None and not (c >= 1 and math.isfinite(c) and c == int(c)):
            raise SpecError(
                "encoder_counts",
                f"{{encoder_counts}} must be a whole number of counts >= 1, got {c}",
            )
        d = self.delay
        if d is not None and not (d >= 0 and math.isfinite(d)):
            raise SpecError("delay", f"{{delay}} must be a number of seconds >= 0, got {d}")

    def _check_grids(self):
        period, t1, delay = self.period, self.horizon, self.delay_s
        if self.sensor_seed != 0 and not self.has_sensors:
            raise SpecError(
                "sensor_seed", "{sensor_seed} seeds the sensors' noise, and this run reads its "
                "state without sensors: add a noise ({noise_deg}, {noise_bar}) under sampled "
                "control, or drop it"
            )  # fmt: skip
        if period is None:
            hz = self.valve_frequency
            if hz is not None and self.step is not None:  # fixed steps resolve the spool
                _grid("valve_hz", check_valve_step, hz, self.step, self.save_dt, "{valve_hz}")
            if hz is not None and self.step is None and self.valve_steps > MAX_STEPS:
                raise SpecError(
                    "valve_hz",
                    f"{{valve_hz}} = {hz:g} Hz under continuous control takes the adaptive "
                    f"solver about {self.valve_steps:.2g} steps over {{t1}} {t1:g} s, more "
                    f"than {MAX_STEPS:.0e} (hours per run); use a slower valve, a shorter "
                    "{t1} or sampled control ({sample_period}), where the valve costs no steps",
                )
            if self.has_sensors:
                raise SpecError(
                    next(
                        (f for f in SENSOR_OPTIONS if getattr(self, f) is not None), "sample_period"
                    ),
                    "the sensors ({noise_deg}, {noise_bar}, {encoder_counts}, or a -real "
                    "scenario's own) need sampled control (a scenario with a sample period, or "
                    "{sample_period})",
                )
        else:
            if self.engine == "fixed" or self.dt is not None:  # the hold: whole fixed steps
                which = "dt" if self.dt is not None else "sample_period"
                step = "the step {dt}" if self.dt is not None else "the fixed engine's step"
                _grid(which, whole_steps, period, self.step, "{sample_period}", step)
            hint = f" (e.g. {{save_dt}} {_save_step_hint(self.save_dt, period, t1):g})"
            held = "the sample period ({sample_period})"
            _grid("save_dt", whole_steps, self.save_dt, period, "{save_dt}", held, hint)
            if delay:
                _grid("delay", whole_steps, delay, period, "{delay}", held)
        if period is None and self.has_supply and self.step is not None:
            if self.step > CYLINDER_STEP * (1 + 1e-9):
                raise SpecError(
                    "dt",
                    f"{{dt}} = {self.step:.4g} s is too coarse for the valve-controlled "
                    "cylinder under continuous control (its pressure loop closes at about "
                    f"1e4 1/s); use {{dt}} 1/4800 ({CYLINDER_STEP:.4g} s) or less, the "
                    "default, or adaptive steps",
                )
        for field, size, what in (
            ("dt", self.step, "fixed steps"),
            ("sample_period", period, "sample periods"),
        ):
            if size is not None and t1 / size > MAX_STEPS:
                raise SpecError(
                    field,
                    f"{{t1}} / {{{field}}} = {t1 / size:.3g} {what} is more than {MAX_STEPS:.0e} "
                    f"(minutes to hours per rollout); use a larger {{{field}}} or a shorter {{t1}}",
                )
        n = _grid("save_dt", whole_steps, t1, self.save_dt, "{t1}", "{save_dt}")
        if n > MAX_SAVED:
            raise SpecError(
                "save_dt",
                f"{{t1}} / {{save_dt}} = {n} saved times is more than {MAX_SAVED}; use a "
                "larger {save_dt}",
            )
        if self.step is None and self.step_budget > MAX_STEPS:  # adaptive steps
            raise SpecError(
                "t1",
                f"{{t1}} = {t1:g} s allows the adaptive solver {self.step_budget:.3g} steps "
                f"(5000 a simulated second), more than {MAX_STEPS:.0e} (hours per run); use "
                f"a {{t1}} of {MAX_STEPS / 5000:g} s or less",
            )
        _grid("delay", check_delay_horizon, delay, t1, "{delay}")
        if period is None and delay > 0 and self.step is None:  # adaptive steps
            need = 2.0 * t1 / delay  # steps of |lambda dt| <= 1 on the Padé pole -2 / delay
            if need > self.step_budget:
                raise SpecError(
                    "delay",
                    f"{{delay}} = {delay:g} s under continuous control is a Padé state with "
                    f"pole 2 / delay = {2.0 / delay:.3g} 1/s, which takes the adaptive solver "
                    f"about {need:.2g} steps over {{t1}} {t1:g} s, more than its "
                    f"{self.step_budget} (it would stop as a solver failure); use "
                    f"{{delay}} {2.0 * t1 / self.step_budget:.3g} s or more, or sampled control "
                    "({sample_period})",
                )
        if period is None and delay > 0 and self.step is not None:
            if self.engine == "fixed" and self.dt is None:
                fix = f"use {{delay}} {2 * self.step:.4g} or more, or {{engine}} adaptive"
            elif self.engine == "adaptive":
                fix = f"use {{dt}} {delay / 2:.4g} or less, or adaptive steps (no {{dt}})"
            else:  # (the fast loop's step divides the save step)
                n = math.ceil(self.save_dt / (delay / 2.0) - 1e-9)  # steps per save step
                fix = f"use {{dt}} {self.save_dt:g}/{n} or a longer delay"
            _grid("delay", check_pade_step, delay, self.step, fix, self.save_dt, "{delay}")

    # ------------------------------------------------------------------ the run's values
    def _own(self, option: str):
        return self.scenario_obj.options.get(option)

    @property
    def scenario_obj(self) -> Scenario:
        """The scenario as a :class:`Scenario`."""
        s = self.scenario
        return s if isinstance(s, Scenario) else get_scenario(s)

    @property
    def horizon(self) -> float:
        """The horizon [s]: ``t1`` or the scenario's."""
        return self.scenario_obj.t1 if self.t1 is None else self.t1

    @property
    def saturation(self) -> float:
        """The current saturation [mA]: ``umax`` or the scenario's."""
        return self.scenario_obj.umax if self.umax is None else self.umax

    @property
    def period(self) -> float | None:
        """The control period [s] (None: continuous control)."""
        p = self.sample_period
        return self.scenario_obj.sample_period if p == "scenario" else p

    @property
    def step(self) -> float | None:
        """The fixed step [s] the engine takes (None: adaptive steps)."""
        if self.engine == "fixed" and self.dt is None:
            return default_step(self.period is None, self.has_supply, self.valve_frequency)
        return self.dt

    @property
    def valve_frequency(self) -> float | None:
        """The servo valve's natural frequency [Hz] (:meth:`valve`'s; None for the static
        valve), in plain Python."""
        if self.valve_hz is None and self.valve_zeta is None:
            return None
        hz = self._own("valve_hz") if self.valve_hz is None else self.valve_hz
        return None if hz is None else float(hz)

    @property
    def has_supply(self) -> bool:
        """Whether the plant has a supply pressure (the valve-controlled cylinder): given, or
        the scenario's own."""
        return self.supply_bar is not None or self._own("supply_bar") is not None

    @property
    def step_budget(self) -> int:
        """The most steps the adaptive solver takes in this run (a run that needs more stops
        as a solver failure): it grows with the horizon, of which about 1.1e3 steps per
        simulated second are used, and under continuous control with the valve's spool
        (:attr:`valve_steps`)."""
        return max(100_000, int(5_000 * self.horizon), self.valve_steps)

    @property
    def valve_steps(self) -> int:
        """The adaptive solver's steps for the valve's spool under continuous control:
        :data:`VALVE_STEPS_PER_RAD` per radian of omega = 2 pi hz over the horizon (0 for the
        static valve, and under sampled control, where the hold is exact)."""
        hz = self.valve_frequency
        if hz is None or self.period is not None or not math.isfinite(hz):
            return 0
        return int(VALVE_STEPS_PER_RAD * 2.0 * math.pi * hz * self.horizon)

    @property
    def delay_s(self) -> float:
        """The transport delay [s]: ``delay`` or the scenario's (0 without one)."""
        return float(self._own("delay") or 0.0) if self.delay is None else self.delay

    @property
    def has_sensors(self) -> bool:
        """Whether the law reads sensors (:meth:`sensors` is not None): the scenario's own, or
        a noise or an encoder given."""
        nd, nb, c = (getattr(self, f) for f in SENSOR_OPTIONS)
        return bool(set(SENSOR_OPTIONS) & set(self.scenario_obj.options)) or bool(
            nd or nb or c is not None
        )

    def hydraulics(self) -> Hydraulics | None:
        """The :class:`ehaarm.Hydraulics` of the supply and rod fields, each replacing only its
        own part of the scenario's own; None when none is given (the scenario's own then
        apply; rod 0: the symmetric load-pressure model)."""
        if self.supply_bar is None and not self.supply_rise and self.rod_mm is None:
            return None
        bar = self._own("supply_bar") if self.supply_bar is None else self.supply_bar
        rod = self._own("rod_mm") if self.rod_mm is None else self.rod_mm
        return Hydraulics(
            supply=bar * BAR, rise=float(self.supply_rise or 0.0), rod=rod * MM if rod else None
        )

    def valve(self) -> Valve | None:
        """The :class:`ehaarm.Valve` of ``valve_hz`` and ``valve_zeta`` (each replacing its
        part of the scenario's own; zeta 0.7 by default); None when neither is given."""
        hz = self.valve_frequency
        if hz is None:
            return None
        zeta = self.valve_zeta
        if zeta is None:
            zeta = self._own("valve_zeta") if self.valve_hz is None else 0.7
        return Valve(hz=hz, zeta=zeta)

    def sensors(self, key=None) -> Sensors | None:
        """The :class:`ehaarm.Sensors` the law reads: the scenario's own with each sensor field
        given replacing its own part (None when neither has any, or none but zeros are given
        to a scenario without its own); ``key``: the noise's key data (default from
        ``sensor_seed``)."""
        if not self.has_sensors:
            return None
        own = self.scenario_obj.plant_options().get("sensors")
        nd, nb, c = (getattr(self, f) for f in SENSOR_OPTIONS)
        if key is None:
            key = jax.random.key_data(jax.random.PRNGKey(self.sensor_seed))
        base = Sensors() if own is None else own
        return dataclasses.replace(base, key=key).with_options(nd, nb, c)

    def plant(self, base: Plant | None = None, sensor_key=None) -> Plant:
        """The simulated plant: ``base`` (default the nominal plant of Table I) with the
        scenario's and these factors, end stops and options (``Scenario.plant``), and the
        pressure the law reads (``pressure_reading``)."""
        plant = self.scenario_obj.plant(
            dict(self.scales),
            end_stops=self.end_stops,
            base=base,
            hydraulics=self.hydraulics(),
            valve=self.valve(),
            sensors=self.sensors(sensor_key),
            delay=self.delay,
        )
        if self.pressure_reading is None:
            return plant
        hyd = dataclasses.replace(plant.hydraulics, reading=self.pressure_reading)
        return dataclasses.replace(plant, hydraulics=hyd)

    def q0(self) -> jnp.ndarray:
        """The initial joint angles [rad], (2,)."""
        if self.q0_deg is None:
            return self.scenario_obj.q0()
        return jnp.asarray(np.multiply(self.q0_deg, DEG))

    def check_start(self, plant: Plant, ppc, demand) -> None:
        """A SpecError (``q0_deg``) if the initial state is outside the ``plant``'s joint
        ranges or outside the PPC envelope at t = 0."""
        q0 = self.q0()
        if plant.stops is not None:
            why = joint_range_error(np.asarray(q0) / DEG, plant.stops)
            if why:
                raise SpecError(
                    "q0_deg", f"{{q0_deg}}: {_text(why)} (or turn the end stops off: {{end_stops}})"
                )
        try:
            check_initial_state(ppc, demand, q0)
        except EhaarmError as err:
            raise SpecError("q0_deg", "{q0_deg}: " + _text(err)) from None


def _save_step_hint(save_dt: float, period: float, t1: float) -> float:
    """A save step near ``save_dt`` that is a multiple of the sample period and divides t1
    (the period itself if no other does)."""
    k = max(1, min(round(save_dt / period), round(t1 / period)))
    while k > 1 and abs(round(t1 / (k * period)) * k * period - t1) > 1e-9 * max(1.0, t1):
        k -= 1
    return k * period
