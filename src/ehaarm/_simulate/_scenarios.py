"""The paper's named scenarios (docs/model.md) and the default initial state."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from .._control._demand import SineDemand
from .._control._ppc import PPC, envelope_margin
from .._errors import EhaarmError
from .._model import Hydraulics, Plant, Sensors, Valve, scale_plant
from .._units import BAR, DEG, MM

# The paper gives no initial state; default: at rest on the lower end stops, p_L = 0 (an
# equilibrium because the stops carry the arm's weight).
DEFAULT_Q0_DEG = (29.84, 47.85)
# Steady state: t >= 10 s.
STEADY_FROM_S = 10.0
# The sampled bench's controller period [s].
BENCH_PERIOD_S = 5e-3

# The parametric uncertainty of section IV-C, as factors on Table I.
IV_C_FACTORS = {
    "m1": 1.5,
    "m2": 1.5,
    "mf": 1.5,
    "L1": 1.3,
    "L2": 0.7,
    "I1": 0.7,
    "I2": 1.3,
    "mu": 1.5,
}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named scenario: demands q_id = A_i sin(f_i pi t) + offset_i [deg], plant scaling,
    saturation and control mode."""

    name: str
    paper: str
    amplitude_deg: tuple[float, float]
    freq_pi: tuple[float, float]  # omega_i / pi [1/s]
    offset_deg: tuple[float, float]
    scales: dict = dataclasses.field(default_factory=dict)
    umax: float = math.inf  # [mA]
    sample_period: float | None = None  # [s]; None: continuous-time control
    t1: float = 20.0
    q0_deg: tuple[float, float] = DEFAULT_Q0_DEG
    # the plant's options beyond the paper's model (``REAL_BENCH``'s keys), off when absent
    options: dict = dataclasses.field(default_factory=dict)

    def plant_options(self) -> dict:
        """The scenario's plant options as ``Plant`` fields (hydraulics, valve, sensors,
        delay); {} for the paper's scenarios."""

        o = self.options
        out = {}
        if "supply_bar" in o:
            rod = o.get("rod_mm")
            out["hydraulics"] = Hydraulics(
                supply=o["supply_bar"] * BAR, rod=None if rod is None else rod * MM
            )
        if "valve_hz" in o:
            out["valve"] = Valve(hz=o["valve_hz"], zeta=o["valve_zeta"])
        if {"noise_deg", "noise_bar", "encoder_counts"} & set(o):
            out["sensors"] = Sensors(
                noise_q=o.get("noise_deg", 0.0) * DEG,
                noise_p=o.get("noise_bar", 0.0) * BAR,
                counts=o.get("encoder_counts", math.inf),
            )
        if "delay" in o:
            out["delay"] = o["delay"]
        return out

    def ablation(self) -> dict[str, "Scenario"]:
        """This scenario with each effect of :data:`REAL_EFFECTS` that it has switched off in
        turn ("without <effect>"), and with none of them ("none"), keyed by those labels;
        {} for a scenario without plant options."""
        if not self.options:
            return {}
        out = {}
        for effect, keys in REAL_EFFECTS.items():
            if set(keys) & set(self.options):
                opts = {k: v for k, v in self.options.items() if k not in keys}
                out[f"without {effect}"] = dataclasses.replace(self, options=opts)
        out["none"] = dataclasses.replace(self, options={})
        return out

    def demand(self) -> SineDemand:
        """The demands q_id = A_i sin(f_i pi t) + offset_i, in rad."""
        return SineDemand(
            amplitude=np.multiply(self.amplitude_deg, DEG),
            omega=np.multiply(self.freq_pi, math.pi),
            offset=np.multiply(self.offset_deg, DEG),
        )

    def plant(
        self,
        extra_scales: dict | None = None,
        *,
        end_stops: bool = True,
        base: Plant | None = None,
        hydraulics=None,
        valve=None,
        sensors=None,
        delay: float | None = None,
    ) -> Plant:
        """The simulated plant: ``base`` (default: the nominal plant of Table I), times the
        scenario's factors, times any extra factors (which multiply, not replace, the
        scenario's); ``end_stops=False`` removes the joints' end stops; ``hydraulics`` (a
        :class:`ehaarm.Hydraulics`) adds the hydraulics beyond the paper's model, ``valve``
        (:class:`ehaarm.Valve`) the servo valve's dynamics, ``sensors``
        (:class:`ehaarm.Sensors`) and ``delay`` [s] what a sampled law reads and the delay of
        its command (``Plant``); each that is None takes the scenario's own
        (:meth:`plant_options`; none for the paper's scenarios)."""
        factors = dict(self.scales)
        for k, v in (extra_scales or {}).items():
            factors[k] = factors.get(k, 1.0) * v
        base = Plant() if base is None else base
        if not end_stops:
            base = dataclasses.replace(base, stops=None)
        given = {"hydraulics": hydraulics, "valve": valve, "sensors": sensors, "delay": delay}
        opts = {**self.plant_options(), **{k: v for k, v in given.items() if v is not None}}
        if opts:
            base = dataclasses.replace(base, **opts)
        return scale_plant(base, factors)

    def q0(self) -> jnp.ndarray:
        """The initial joint angles [rad], (2,): ``q0_deg`` (default: at rest on the lower end stops)."""
        return jnp.asarray(np.multiply(self.q0_deg, DEG))

    def demand_text(self) -> str:
        """The demands q_id = A_i sin(f_i pi t) + offset_i [deg] as a line of text."""
        a, f, o = self.amplitude_deg, self.freq_pi, self.offset_deg
        return (
            f"q1d = {a[0]:g} sin({f[0]:g} pi t) + {o[0]:g} deg, "
            f"q2d = {a[1]:g} sin({f[1]:g} pi t) + {o[1]:g} deg"
        )


_A, _O = (33.0, 34.0), (72.8, 91.9)
# The bench beyond the paper's model (docs/model.md gives the source of each value).
REAL_BENCH = {
    "supply_bar": 50.0,  # V-A: the pump station's supply; the chambers stay below it
    "rod_mm": 16.0,  # UG1511R25/16-80 cylinders: 25 mm bore (A_p), 16 mm rod
    "valve_hz": 100.0,  # FF-102 servo valves: no data in the paper; typical, assumed
    "valve_zeta": 0.7,
    "delay": BENCH_PERIOD_S,  # one period: the command of sample k goes out at k + 1
    "encoder_counts": 10000.0,  # incremental encoder: 2500 lines x 4 (assumed)
    "noise_bar": 0.1,  # DMP 331 transducers (0.5 % of 100 bar accuracy; noise assumed 0.1)
}
# each effect of the realistic bench and the scenario options that make it (the ablation)
REAL_EFFECTS = {
    "supply pressure": ("supply_bar", "rod_mm"),  # (the chambers need the supply)
    "asymmetric cylinder": ("rod_mm",),
    "valve dynamics": ("valve_hz", "valve_zeta"),
    "command delay": ("delay",),
    "sensors": ("encoder_counts", "noise_bar", "noise_deg"),
}
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("sim-pid", "IV-A", _A, (1.0, 2.0), _O),
        Scenario("sim-tbc", "IV-B", _A, (1.0, 2.0), _O),
        Scenario("sim-uncertain", "IV-C", _A, (1.3, 1.5), _O, scales=IV_C_FACTORS, umax=20.0),
        Scenario("bench-a", "V-A", _A, (0.5, 1.0), _O, umax=20.0, sample_period=BENCH_PERIOD_S),
        Scenario("bench-b", "V-B", _A, (0.8, 1.0), _O, umax=20.0, sample_period=BENCH_PERIOD_S),
        Scenario(
            "bench-a-real",
            "V-A",
            _A,
            (0.5, 1.0),
            _O,
            umax=20.0,
            sample_period=BENCH_PERIOD_S,
            options=REAL_BENCH,
        ),
        Scenario(
            "bench-b-real",
            "V-B",
            _A,
            (0.8, 1.0),
            _O,
            umax=20.0,
            sample_period=BENCH_PERIOD_S,
            options=REAL_BENCH,
        ),
    )  # fmt: skip
}
"""The scenarios by name: the paper's simulations (sim-pid, sim-tbc: section IV-A/B;
sim-uncertain: IV-C, the plant's parameters scaled and the current saturated at 20 mA), its
bench runs (bench-a, bench-b: V-A/B, sampled control with a 5 ms zero-order hold) and the
same bench runs with the bench's hydraulics, cylinders, valve dynamics, command delay and
sensors (bench-a-real, bench-b-real; docs/model.md)."""


def get_scenario(name: str) -> Scenario:
    """The scenario named ``name`` (a key of :data:`SCENARIOS`: sim-pid, sim-tbc,
    sim-uncertain, bench-a, bench-b, bench-a-real, bench-b-real); an unknown name raises
    :class:`EhaarmError` with the names to choose from."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise EhaarmError(
            f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}"
        ) from None


def check_initial_state(ppc: PPC, demand, q0) -> None:
    """Refuse an initial state whose error is not strictly inside the PPC envelope at t = 0."""
    q0 = jnp.asarray(q0, dtype=float)
    e0 = q0 - demand(0.0)
    if float(envelope_margin(ppc, 0.0, e0)) <= 0:
        lo = np.asarray(ppc.k_lo * ppc.rho0) / DEG
        hi = np.asarray(ppc.k_hi * ppc.rho0) / DEG
        raise EhaarmError(
            f"initial state q0 = {np.round(np.asarray(q0) / DEG, 2).tolist()} deg gives error "
            f"{np.round(np.asarray(e0) / DEG, 2).tolist()} deg, outside the PPC envelope at t = 0 "
            f"({lo.round(1).tolist()} .. {hi.round(1).tolist()} deg); choose q0 closer to the "
            "demand, or a wider envelope (rho0)"
        )
