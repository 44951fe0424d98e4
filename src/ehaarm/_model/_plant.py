"""The simulated plant (:class:`Plant`): the arm (``_arm``), its two actuators
(``_actuator``), the joints' end stops (``_end_stops``), the hydraulics beyond the paper's
model (``_hydraulics``), the servo valves (``_valve``) and the sensors (``_sensors``); its
state-space vector field (8) (:func:`vector_field`), the scaling of its parameters
(:func:`scale_plant`) and its plain-Python view for file metadata
(:func:`plant_to_dict`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from ._actuator import ActuatorParams
from ._arm import ArmParams, acceleration
from ._end_stops import EndStops, contact_torque
from ._hydraulics import (
    Hydraulics,
    area_ratio,
    chamber_rates,
    load_pressure_rate,
    range_lengths,
)
from ._sensors import Sensors
from ._valve import Valve, valve_drive


class Plant(eqx.Module):
    """The simulated plant: an arm, its two actuators, the joints' end stops (``stops=None``:
    no end stops, the joints can pass their ranges) and the hydraulics beyond the paper's
    model (``hydraulics=None``, the default: the paper's (2)-(3)); for sampled control, the
    servo valve's dynamics (``valve=None``: the static valve of (41)), the sensors the law
    reads (``sensors=None``: the true state); and the transport delay of the valve command
    [s] (``delay``; sampled control: a whole number of sample periods, the current applied
    over [kT, (k+1)T) is the saturated command of sample k - delay / T, 0 before the
    first; continuous control: a first-order Padé approximation, ``pade_delay``).
    ``delay_varied`` [s], for a sweep that varies the delay in one program: the delay that
    applies, at most ``delay`` (sampled: rounded to whole periods, ``delay`` the length of
    the command buffer); None: ``delay``."""

    arm: ArmParams = eqx.field(default_factory=ArmParams)
    actuator: ActuatorParams = eqx.field(default_factory=ActuatorParams)
    stops: EndStops | None = eqx.field(default_factory=EndStops)
    hydraulics: Hydraulics | None = None
    valve: Valve | None = None
    sensors: Sensors | None = None
    delay: float = eqx.field(static=True, default=0.0)
    delay_varied: Float[ArrayLike, "*#batch"] | None = None

    def __check_init__(self):
        self._check_stroke()
        if not (self.delay >= 0 and math.isfinite(self.delay)):
            raise EhaarmError(f"Plant.delay must be a number of seconds >= 0, got {self.delay}")
        d = self.delay_varied
        if d is not None and not isinstance(d, jax.core.Tracer):
            d = jax.device_get(d)
            if not ((d >= 0).all() and (d <= self.delay * (1 + 1e-9)).all()):
                raise EhaarmError(
                    f"a varied delay must lie in [0, {self.delay}] s (the plant's delay, the "
                    f"buffer's length), got {d}"
                )

    def _check_stroke(self):
        """The cylinders' stroke must hold the travel that the joint ranges use."""
        hyd = self.hydraulics
        if hyd is None:
            return
        act = self.actuator
        fields = (hyd.supply, hyd.stroke, act.kappa, act.varsigma, act.eps)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return
        with jax.ensure_compile_time_eval():  # (concrete values, also while tracing a jit)
            if not math.isfinite(float(jnp.max(hyd.supply))):
                return
            c_lo, c_hi = range_lengths(act)
            travel = jax.device_get(c_hi - c_lo)
            stroke = jax.device_get(hyd.stroke)
        if not (stroke >= travel.max() - 1e-12).all():
            raise EhaarmError(
                f"Hydraulics.stroke {float(stroke.min()):.4g} m is shorter than the travel the "
                f"joint ranges use ({float(travel.max()):.4g} m): give a stroke of at least that"
            )


# Names a user may scale, and which of them must stay strictly positive.
_ARM_NAMES = (
    "m1",
    "m2",
    "mf",
    "I1",
    "I2",
    "Lc1",
    "Lc2",
    "L1",
    "L2",
    "g",
    "mu",
    "viscous",
    "friction_speed",
)
_ACT_NAMES = ("kappa", "varsigma", "eps", "A_p", "K_sv", "a0", "a1", "b0")
# of a plant that has Hydraulics
_HYD_NAMES = ("supply", "beta", "dead", "rated_flow", "leak_in", "leak_ex")
SCALABLE = _ARM_NAMES + _ACT_NAMES + _HYD_NAMES
"""The plant parameters :func:`scale_plant` (``RunSpec.scales``, ``--scale NAME=FACTOR``) may multiply by a factor:
the arm's, the actuators' and, on a plant with hydraulics, the supply pressure, the bulk
modulus, the dead volume, the valve's rated flow and the two leakages."""
_MAY_BE_ZERO = frozenset({"mf", "g", "mu", "viscous", "eps", "a1", "leak_in", "leak_ex"})


def check_scale(name: str, factor: float) -> None:
    """Refuse, in one line (:class:`EhaarmError`), a scale ``factor`` for the plant parameter
    ``name`` that :func:`scale_plant` cannot apply: a name not in :data:`SCALABLE`, a factor
    that is not finite or is negative, or zero for a parameter that must stay positive."""
    if name not in SCALABLE:
        raise EhaarmError(f"unknown plant parameter {name!r}; choose one of {', '.join(SCALABLE)}")
    zero = name in _MAY_BE_ZERO
    if not math.isfinite(factor):
        raise EhaarmError(f"scale factor for {name} must be finite, got {factor}")
    if factor < 0 or (factor == 0 and not zero):
        raise EhaarmError(
            f"scale factor for {name} must be {'>= 0' if zero else '> 0'} ({name} must stay "
            f"{'>= 0' if zero else 'positive'}), got {factor}"
        )


def scale_plant(plant: Plant, factors: Mapping[str, float | ArrayLike]) -> Plant:
    """Return a copy of ``plant`` with each named parameter multiplied by its factor.

    Works on traced factors too (vmap over a batch of factor vectors); their values are
    then not validated.

    >>> p = scale_plant(Plant(), {"m1": 1.5, "L2": 0.7})
    """
    arm = {}
    act = {}
    hyd = {}
    for name, factor in factors.items():
        if isinstance(factor, jax.core.Tracer):  # inside vmap/jit: the name, not the value
            check_scale(name, 1.0)
        else:
            check_scale(name, float(factor))
        if name in _ARM_NAMES:
            arm[name] = getattr(plant.arm, name) * factor
        elif name in _HYD_NAMES:
            if plant.hydraulics is None:
                raise EhaarmError(
                    f"cannot scale {name!r}: the plant has no supply pressure (the paper's "
                    "model); give it one first (Plant.hydraulics, e.g. Hydraulics(supply=50 * BAR))"
                )
            hyd[name] = getattr(plant.hydraulics, name) * factor
        else:
            act[name] = getattr(plant.actuator, name) * factor
    return dataclasses.replace(
        plant,
        arm=dataclasses.replace(plant.arm, **arm),
        actuator=dataclasses.replace(plant.actuator, **act),
        hydraulics=plant.hydraulics if not hyd else dataclasses.replace(plant.hydraulics, **hyd),
    )


def plant_to_dict(plant: Plant) -> dict:
    """Plain-Python view of the parameters, for file metadata."""
    out = {}
    for part in (plant.arm, plant.actuator):
        for f in dataclasses.fields(part):
            v = getattr(part, f.name)
            out[f.name] = v if isinstance(v, bool) else jax.device_get(v).tolist()
    hyd = plant.hydraulics
    out["hydraulics"] = None if hyd is None else _hydraulics_dict(plant)
    sen = plant.sensors
    out["sensors"] = (
        None
        if sen is None
        else {
            "noise_q_rad": jax.device_get(sen.noise_q).tolist(),
            "noise_p_Pa": jax.device_get(sen.noise_p).tolist(),
            "counts_per_rev": None  # inf: no quantisation
            if not math.isfinite(float(jnp.max(sen.counts)))
            else jax.device_get(sen.counts).tolist(),
            "key": jax.device_get(sen.key).tolist(),
        }
    )
    out["delay_s"] = (
        plant.delay if plant.delay_varied is None else jax.device_get(plant.delay_varied).tolist()
    )
    out["valve"] = (
        None
        if plant.valve is None
        else {
            "hz": jax.device_get(plant.valve.hz).tolist(),
            "zeta": jax.device_get(plant.valve.zeta).tolist(),
        }
    )
    if plant.stops is None:
        out["end_stops"] = None
    else:
        out["end_stops"] = {
            f.name: jax.device_get(getattr(plant.stops, f.name)).tolist()
            for f in dataclasses.fields(plant.stops)
        }
    return out


def _hydraulics_dict(plant: Plant) -> dict:
    hyd = plant.hydraulics
    out = {"supply_Pa": jax.device_get(hyd.supply).tolist()}
    if jax.device_get(hyd.rise).any():
        out["rise_s"] = jax.device_get(hyd.rise).tolist()
    if hyd.rod is not None:
        out["rod_m"] = jax.device_get(hyd.rod).tolist()
        out["area_ratio"] = jax.device_get(area_ratio(plant)).tolist()
        out["reading"] = hyd.reading_name
    if math.isfinite(float(jnp.max(hyd.supply))):  # the cylinder's (not the paper's model)
        for name, unit in _HYD_UNITS.items():
            out[f"{name}_{unit}"] = jax.device_get(getattr(hyd, name)).tolist()
    return out


_HYD_UNITS = {
    "tank": "Pa",
    "beta": "Pa",
    "stroke": "m",
    "dead": "m3",
    "rated_flow": "m3_per_s",
    "rated_current": "mA",
    "rated_drop": "Pa",
    "leak_in": "m3_per_s_Pa",
    "leak_ex": "m3_per_s_Pa",
    "cavitation": "Pa",
}


def has_chambers(plant: Plant) -> bool:
    """Whether the plant models the two chamber pressures (``Hydraulics.rod``): its state
    then carries p_b beside p_L."""
    return plant.hydraulics is not None and plant.hydraulics.rod is not None


def vector_field(
    plant: Plant, q, qdot, p_L, u, t: Float[ArrayLike, "*#batch"] = 0.0, p_b=None
) -> tuple[ArrayLike, ...]:
    """The state-space model (8) with the end stops' contact torque and, if the plant has
    them, the hydraulics of :class:`Hydraulics`: returns (qdot, qddot, p_L dot) for valve
    current u [mA] at time t [s] (which only a supply build-up reads); a plant with chambers
    (:func:`has_chambers`) takes p_b [Pa] and returns p_b dot after them."""
    tau_c = contact_torque(plant.stops, q, qdot)
    qddot = acceleration(plant.arm, plant.actuator, q, qdot, p_L, tau_c)
    if has_chambers(plant):
        if p_b is None:
            raise ValueError("a plant with chambers needs p_b")
        return (qdot, qddot) + chamber_rates(plant, u, p_L, p_b, q, qdot, t)
    if plant.hydraulics is not None:
        return qdot, qddot, load_pressure_rate(plant, u, p_L, q, qdot, t)
    return qdot, qddot, valve_drive(plant.actuator, u) - plant.actuator.b0 * p_L
