"""Plants drawn with parametric uncertainty, for the sweep and the tuner alike.

Sample ``i`` draws its factors from ``fold_in(PRNGKey(seed), i)`` alone, so it does not
depend on how many samples are drawn or how they are cut into chunks. Each varied parameter
p with range [lo, hi] gets a factor (multiplying the base plant's value):

- ``uniform``: lo + (hi - lo) U;
- ``lognormal``: exp(N(m, s^2)) with median sqrt(lo hi), m = log sqrt(lo hi), and
  s = log(hi / lo) / (2 * 1.96), so that lo and hi are the 2.5 % and 97.5 % quantiles.

With ``paper_sample0``, sample 0 is the paper's IV-C case (m1, m2, mf x1.5; L1 x1.3; L2
x0.7; I1 x0.7; I2 x1.3; mu x1.5) for every varied parameter whose IV-C factor (1 for those
IV-C leaves alone) lies in its range: with the default ranges it is exactly the paper's
case.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._errors import EhaarmError, SpecError, check_seed, is_real_number, parse_float
from ..._errors import template_text as _text
from ..._model import Plant, check_scale, scale_plant
from ..._simulate import IV_C_FACTORS
from ..._units import BAR, DEG, MM
from ._sensitivity import check_base_samples, design

# ----------------------------------------------------------------------------- sampling
DEFAULT_VARY = ("m1", "m2", "mf", "I1", "I2", "L1", "L2", "mu")
"""The parameters a sweep varies by default: the masses, inertias, link lengths and friction that
section IV-C perturbs."""
DEFAULT_RANGE = (0.5, 1.5)
"""The default factor range (lo, hi) of each varied parameter: 0.5 to 1.5 times nominal."""
# The largest sweep: sample i's key is fold_in(PRNGKey(seed), i) with i a 32-bit integer.
MAX_SAMPLES = 2**31
"""The most samples one sweep holds: sample indices are 31-bit keys (a study of more is split
into sweeps of different seeds)."""

# The paper's IV-C case (section IV-C): sample 0 of a default sweep.
PAPER_CASE = IV_C_FACTORS
DISTRIBUTIONS = ("uniform", "lognormal")
# lo and hi are the 2.5 % and 97.5 % quantiles of the lognormal: z = 1.96.
_Z975 = 1.959963984540054
_ARM_FIELDS = ("m1", "m2", "mf", "I1", "I2", "Lc1", "Lc2", "L1", "L2", "g", "mu", "friction_speed")
# and, for a plant with a supply pressure (--supply-bar), the supply pressure
# Options whose default is none (0 or infinite) cannot be scaled: they vary over absolute
# ranges, in their command-line units (Hz, -, deg, bar); the plant gets the option for them.
ABSOLUTE = {
    "valve_hz": lambda p: p.valve.hz,
    "valve_zeta": lambda p: p.valve.zeta,
    "noise_deg": lambda p: p.sensors.noise_q,
    "noise_bar": lambda p: p.sensors.noise_p,
    "supply_rise": lambda p: p.hydraulics.rise,
    "delay": lambda p: p.delay_varied,  # [s]: whole periods up to the buffer's length
    "rod_mm": lambda p: p.hydraulics.rod,  # the chambers' rod (with a supply)
    "encoder_counts": lambda p: p.sensors.counts,  # rounded to whole counts per revolution
}
"""The plant options a sweep varies over absolute values rather than as factors of a nominal
value (their nominal is none: 0 or infinite), in the units of their names: ``valve_hz`` [Hz],
``valve_zeta`` [-], ``noise_deg`` [deg], ``noise_bar`` [bar], ``supply_rise`` [s], ``delay``
[s], ``rod_mm`` [mm], ``encoder_counts`` [counts per revolution]; each maps to the field of the
plant it sets. A degradation curve cannot vary them (:func:`check_radius_names`), and the
paper's case (sample 0) has none of them."""
_TO_FIELD = {"noise_deg": DEG, "noise_bar": BAR, "rod_mm": MM}  # the field's unit
_VARIABLE = _ARM_FIELDS + ("supply",) + tuple(ABSOLUTE)


def check_radius_names(names) -> None:
    """Refuse, in one line (:class:`EhaarmError`), varied parameters ``names`` that a
    degradation curve cannot vary: a curve scales every factor around 1 (a radius r gives
    [1 - r, 1 + r]), and the options of :data:`ABSOLUTE` vary over absolute ranges, with no
    nominal factor."""
    absolute = [n for n in names if n in ABSOLUTE]
    if absolute:
        raise SpecError(
            "radius",
            f"{{radius}} scales factors around 1, and {', '.join(absolute)} vary over absolute "
            "ranges: vary them in a plain sweep ({vary} NAME=LO:HI, no {radius})",
        )


@dataclasses.dataclass(frozen=True)
class VarySpec:
    """Which plant parameters vary, over which ranges of factors, by which distribution."""

    names: tuple[str, ...] = DEFAULT_VARY
    lo: tuple[float, ...] = tuple(DEFAULT_RANGE[0] for _ in DEFAULT_VARY)
    hi: tuple[float, ...] = tuple(DEFAULT_RANGE[1] for _ in DEFAULT_VARY)
    dist: str = "uniform"
    paper_sample0: bool = True
    # a degradation curve's radius r (lo, hi then 1 -+ r, or 1 / (1 + r) and 1 + r):
    # sample_factors forms the factors from r itself, so that they scale one draw exactly
    radius: float | None = None
    # "random" (each sample from its own key) or "sobol": Saltelli's design of
    # ``base_samples`` N base points, N (D + 2) samples in SALib's order (_sensitivity.py)
    design: str = "random"
    base_samples: int | None = None
    # per name, the step its values take (0: any value): a delay under sampled control is
    # simulated in whole sample periods and an encoder has whole counts, so their samples
    # are drawn on those grids (uniformly over the grid's points) and recorded as simulated
    quanta: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.quanta is not None:
            object.__setattr__(self, "quanta", tuple(float(q) for q in self.quanta))
            self._check_quanta()
        if self.radius is not None and not (0.0 < self.radius < 1.0):
            raise SpecError("radius", f"{{radius}} must be in (0, 1), got {self.radius!r}")
        if self.radius is not None:
            check_radius_names(self.names)
        if self.design not in ("random", "sobol"):
            raise SpecError(
                "design", f"{{design}} must be random or sobol, got {_text(repr(self.design))}"
            )
        if self.design == "sobol":
            object.__setattr__(self, "base_samples", check_base_samples(self.base_samples))
            if self.dist != "uniform" or self.radius is not None or self.paper_sample0:
                raise SpecError(
                    "design",
                    "{design} sobol samples uniform ranges, without {radius} and without the "
                    "paper's case as sample 0",
                )
        if isinstance(self.names, str) or not all(isinstance(n, str) for n in self.names):
            raise SpecError("vary", "{vary}: names must be a sequence of parameter names")
        for ends in (self.lo, self.hi):
            if isinstance(ends, str) or not all(map(is_real_number, ends)):
                raise SpecError("vary", f"{{vary}}: LO and HI must be numbers, got {_text(ends)}")
        if not self.names:
            raise SpecError("vary", "{vary}: vary at least one parameter")
        if len(set(self.names)) != len(self.names):
            raise SpecError(
                "vary", f"{{vary}}: a parameter is varied twice: {_text(list(self.names))}"
            )
        if not (len(self.lo) == len(self.hi) == len(self.names)):
            raise SpecError("vary", "{vary}: one range per varied parameter")
        if self.dist not in DISTRIBUTIONS:
            raise EhaarmError(f"unknown distribution {self.dist!r}; choose uniform or lognormal")
        for n, lo, hi in zip(self.names, self.lo, self.hi):
            if n not in _VARIABLE:
                raise SpecError(
                    "vary",
                    f"{{vary}}: cannot vary {_text(repr(n))}: the sweep varies the arm's uncertain "
                    f"parameters ({', '.join(_ARM_FIELDS)}) and, with {{supply_bar}}, supply, by "
                    f"factors; {', '.join(ABSOLUTE)} over absolute ranges",
                )
            if n in ABSOLUTE:
                zero_ok = n.startswith("noise") or n in ("supply_rise", "delay")
                low = 0.0 if zero_ok else math.nextafter(0.0, 1.0)
                if n == "encoder_counts":
                    low = 1.0  # at least one count (whole counts, after rounding)
                if not (lo >= low and math.isfinite(hi)):
                    raise SpecError(
                        "vary",
                        f"{{vary}} {n} is an absolute range: LO must be "
                        f"{'>= 0' if low == 0 else '>= 1' if low == 1 else '> 0'}, got {lo}:{hi}",
                    )
            else:
                check_scale(n, lo)
                check_scale(n, hi)
            if not lo <= hi:
                raise SpecError(
                    "vary", f"{{vary}} {n}: the range must have LO <= HI, got {lo}:{hi}"
                )
            if self.dist == "lognormal" and lo <= 0:
                raise SpecError("vary", f"{{vary}} {n}: a lognormal range needs LO > 0, got {lo}")
        flat = [n for n, lo, hi in zip(self.names, self.lo, self.hi) if not lo < hi]
        if self.design == "sobol" and flat:
            raise SpecError(
                "vary",
                f"{{design}} sobol apportions the variance among ranges of some width: "
                f"{', '.join(flat)} has LO = HI (vary it over LO < HI, or do not vary it)",
            )
        absolute = [n for n in self.names if n in ABSOLUTE]
        if absolute and self.paper_sample0:
            raise SpecError(
                "vary",
                f"the paper's case (sample 0) has no {', '.join(absolute)}: vary them with "
                "paper_sample0=False (the command line leaves the paper's case out by itself)",
            )

    def _check_quanta(self):
        if len(self.quanta) != len(self.names) or not all(
            q >= 0 and math.isfinite(q) for q in self.quanta
        ):
            raise SpecError("vary", "{vary}: one step >= 0 per varied parameter")
        for n, lo, hi, q in zip(self.names, self.lo, self.hi, self.quanta):
            if q and not all(abs(v / q - round(v / q)) < 1e-9 for v in (lo, hi)):
                lo_q, hi_q = math.floor(lo / q + 1e-9) * q, math.ceil(hi / q - 1e-9) * q
                raise SpecError(
                    "vary",
                    f"{{vary}} {n}={lo:g}:{hi:g}: {n} is simulated in whole steps of {q:g}, so "
                    f"LO and HI must be multiples of it (e.g. {n}={lo_q:g}:{hi_q:g})",
                )

    def quantised(self, f: np.ndarray) -> np.ndarray:
        """Factors ``f`` (samples x names) with each quantised name's values on its grid
        (rounded to the nearest point within the range)."""
        if not self.quanta or not any(self.quanta):
            return f
        f = np.array(f, dtype=np.float64)
        for j, q in enumerate(self.quanta):
            if q:
                k = np.clip(np.round(f[:, j] / q), round(self.lo[j] / q), round(self.hi[j] / q))
                f[:, j] = k * q
        return f

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "lo": list(self.lo),
            "hi": list(self.hi),
            "dist": self.dist,
            "paper_sample0": self.paper_sample0,
            **({} if self.radius is None else {"radius": self.radius}),
            **(
                {}
                if self.design == "random"
                else {"design": self.design, "base_samples": self.base_samples}
            ),
            **({"quanta": list(self.quanta)} if self.quanta and any(self.quanta) else {}),
        }

    @property
    def design_samples(self) -> int | None:
        """The samples a Sobol design evaluates, N (D + 2); None for random sampling."""
        return None if self.design == "random" else self.base_samples * (len(self.names) + 2)


def parse_vary(items) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
    """``NAME=LO:HI`` texts (e.g. ``"m1=0.5:1.5"``) as the ``(names, lo, hi)`` of a
    :class:`VarySpec`: factors for the arm's parameters, absolute values for those of
    :data:`ABSOLUTE`. LO and HI must be finite numbers; a malformed item raises
    :class:`EhaarmError` that quotes it (the names and ranges are checked by
    :class:`VarySpec`)."""
    names, lo, hi = [], [], []
    for text in items:
        name, sep, rng = text.partition("=")
        a, sep2, b = rng.partition(":")
        try:
            if not (sep and sep2 and name):
                raise ValueError
            lo_v, hi_v = parse_float(a, "LO"), parse_float(b, "HI")
        except (ValueError, EhaarmError):
            raise SpecError(
                "vary", f"{{vary}} expects NAME=LO:HI (e.g. m1=0.5:1.5), got {_text(repr(text))}"
            ) from None
        if not (math.isfinite(lo_v) and math.isfinite(hi_v)):
            raise SpecError(
                "vary", f"{{vary}} {_text(name)}: LO and HI must be finite, got {_text(repr(text))}"
            )
        names.append(name)
        lo.append(lo_v)
        hi.append(hi_v)
    return tuple(names), tuple(lo), tuple(hi)


@functools.partial(jax.jit, static_argnums=2)
def _sample_bits(key, idx, n: int):
    """n uint32 random words per sample index, from fold_in(key, index) alone, as one
    compiled program per length of ``idx`` (op by op, every length would compile each of
    the draw's operations)."""
    return jax.vmap(lambda i: jax.random.bits(jax.random.fold_in(key, i), (n,), jnp.uint32))(idx)


def sample_factors(spec: VarySpec, seed: int, indices) -> np.ndarray:
    """Factors (len(indices), len(spec.names)) [float64] of the given sample indices.

    Sample i uses the key fold_in(PRNGKey(seed), i) only. The random bits are drawn as
    uint32 and mapped to (0, 1) in NumPy float64, so the factors are the same with and
    without jax_enable_x64.
    """
    # scipy is imported where it is used: scipy.special/stats add 2-3.5 s to the start of
    # every command, and only the sweep's samplers need it
    from scipy.special import ndtri

    check_seed(seed, "seed")
    try:
        idx = np.asarray(indices)
        ok = (idx.dtype.kind in "iu" or idx.size == 0) and idx.ndim == 1
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or np.any(idx < 0) or np.any(idx >= MAX_SAMPLES):
        raise EhaarmError(
            f"sample indices must be a list of integers in [0, {MAX_SAMPLES}) (31-bit keys), got "
            f"{str(indices)[:80]}"
        )
    idx = idx.astype(np.int64)
    if idx.size == 0:
        return np.zeros((0, len(spec.names)))
    if spec.design == "sobol":
        x = design(spec.names, spec.lo, spec.hi, spec.base_samples, int(seed))
        if np.any(idx >= x.shape[0]) or np.any(idx < 0):
            raise EhaarmError(f"the Sobol design has {x.shape[0]} samples; index out of range")
        return spec.quantised(np.array(x[idx], dtype=np.float64))
    # (the indices padded to a power of two: a sample's bits depend on its index alone)
    m = max(8, 1 << (idx.size - 1).bit_length())
    padded = np.concatenate([idx, np.zeros(m - idx.size, idx.dtype)]).astype(np.uint32)
    bits = _sample_bits(jax.random.PRNGKey(int(seed)), padded, len(spec.names))
    u = (np.asarray(bits, dtype=np.float64)[: idx.size] + 0.5) / 2.0**32
    lo, hi = np.asarray(spec.lo, float)[None, :], np.asarray(spec.hi, float)[None, :]
    if spec.radius is not None:
        # a degradation curve's radius r: 1 + r w with w = 2u - 1 in (-1, 1) (exact), or
        # (1 + r)^(z / 1.96), z = ndtri(u): the same w or z at every r
        if spec.dist == "uniform":
            f = 1.0 + spec.radius * (2.0 * u - 1.0)
        else:
            f = np.exp(np.log1p(spec.radius) * ndtri(u) / _Z975)
    elif spec.dist == "uniform":
        f = lo + (hi - lo) * u
        for j, q in enumerate(spec.quanta or ()):
            if q:  # uniform over the grid's points lo, lo + q, ..., hi
                m_lo, m_hi = round(spec.lo[j] / q), round(spec.hi[j] / q)
                f[:, j] = q * np.minimum(m_lo + np.floor(u[:, j] * (m_hi - m_lo + 1)), m_hi)
    else:
        sigma = np.log(hi / lo) / (2.0 * _Z975)
        f = np.sqrt(lo * hi) * np.exp(sigma * ndtri(u))
    if spec.paper_sample0 and np.any(idx == 0):
        for j, n in enumerate(spec.names):
            v = PAPER_CASE.get(n, 1.0)
            if spec.lo[j] <= v <= spec.hi[j]:
                f[idx == 0, j] = v
    return spec.quantised(f)


def perturbed_plant(names: tuple[str, ...], factors, nominal: Plant | None = None) -> Plant:
    """The nominal plant with parameter names[j] multiplied by factors[j], or, for the
    options of ``ABSOLUTE``, set to it (traceable: factors may be a traced vector inside
    jit/vmap)."""

    nominal = Plant() if nominal is None else nominal
    plant = scale_plant(nominal, {n: factors[j] for j, n in enumerate(names) if n not in ABSOLUTE})
    for j, n in enumerate(names):
        if n in ABSOLUTE:
            value = factors[j] * _TO_FIELD.get(n, 1.0)
            if n == "encoder_counts":  # an encoder has a whole number of counts
                value = jnp.round(value)
            try:
                if ABSOLUTE[n](plant) is None:  # (the option's field is off on this plant)
                    raise AttributeError(n)
                plant = eqx.tree_at(
                    ABSOLUTE[n], plant, jnp.asarray(value, dtype=jnp.result_type(float))
                )
            except AttributeError:
                raise SpecError(
                    "vary",
                    f"{{vary}}: cannot vary {n}: the plant has no "
                    + {
                        "valve": "valve model",
                        "noise": "sensors",
                        "encoder": "sensors",
                        "supply": "supply pressure",
                        "delay": "varied delay (give the sweep {vary} delay)",
                        "rod": "chambers (give the sweep {rod_mm} or a -real scenario)",
                    }[n.split("_")[0]],
                ) from None
    return plant
