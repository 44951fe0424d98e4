"""The closed loop's vector fields, on the solver's state (q, qdot, p_L / 1e6, ...), shared by
the adaptive path (:func:`ehaarm.simulate`) and the fast loop (:func:`fast_rollout`):

- :func:`closed_loop_rhs`: continuous-time control, the plant (8) driven by the law
  (18)-(30) through the saturation (and the Padé state of a transport delay and the servo
  valve's spool), with the initial values of its further states in :func:`plant_extras`;
- :func:`hold_rhs`: sampled control, the plant alone over one zero-order hold of the law's
  current (through the servo valve's dynamics where the plant has them).
"""

from __future__ import annotations

import jax.numpy as jnp

from .._model import chamber_start, has_chambers, read_pressure, vector_field
from .._units import P_SCALE
from ._link import pade_delay, pade_start, valve_current


def closed_loop_rhs(t, y, args):
    """Vector field of the continuous-time closed loop on the solver's state
    (q, qdot, p_L / 1e6, controller state), followed, where the plant has any, by a dict
    of its own further states (:func:`plant_extras`): "pade", the state of the transport
    delay's Padé approximation (:func:`pade_delay`), "valve", the spool's (u_v, u_v' / omega)
    (:meth:`ehaarm.Valve.rate`), and "p_b", the annulus chambers' pressure / 1e6
    (:class:`ehaarm.Hydraulics`). The command passes the saturation, then the delay, then
    the valve."""
    plant, controller, demand, umax = args
    q, qdot, p_mpa, c = y[:4]
    extra = y[4] if len(y) > 4 else {}
    p_L = p_mpa * P_SCALE
    p_b = extra["p_b"] * P_SCALE if "p_b" in extra else None
    out = controller(t, q, qdot, read_pressure(plant, p_L, p_b), c, demand)
    u = jnp.clip(out.u, -umax, umax)
    d_extra = {}
    if "pade" in extra:
        u, d_extra["pade"] = pade_delay(plant, extra["pade"], u, umax)
    if "valve" in extra:
        u, d_extra["valve"] = plant.valve.rate(u, extra["valve"])
    dq, dqdot, dp, *d_pb = vector_field(plant, q, qdot, p_L, u, t, p_b)
    if d_pb:
        d_extra["p_b"] = d_pb[0] / P_SCALE
    return (dq, dqdot, dp / P_SCALE, out.state_dot) + ((d_extra,) if d_extra else ())


def plant_extras(plant, controller, demand, umax, q0, qdot0, p0, c0, continuous=True) -> dict:
    """The initial values of the closed loop's further states (see :func:`closed_loop_rhs`):
    the Padé state of a continuous-control delay, the valve's spool at rest and the
    chambers' p_b; {} for the paper's plant (under sampled control the chambers' p_b
    only)."""
    extra, p_b = {}, None
    if has_chambers(plant):
        p_b = chamber_start(plant, p0)
        extra["p_b"] = p_b / P_SCALE
    if continuous and plant.delay > 0:
        p_seen = read_pressure(plant, p0, p_b)
        extra["pade"] = pade_start(controller, demand, umax, q0, qdot0, p_seen, c0)
    if continuous and plant.valve is not None:
        extra["valve"] = (jnp.zeros_like(q0), jnp.zeros_like(q0))
    return extra


def hold_rhs(plant, t, x, u, e0, s):
    """Vector field of the plant alone on x = (q, qdot, p_L / 1e6[, p_b / 1e6 with
    chambers]) at time t, s [s] into a hold of the current u that began at the valve's
    state e0 (:func:`valve_current`)."""
    u_v = valve_current(plant, u, e0, s)
    p_b = x[3] * P_SCALE if len(x) > 3 else None
    d = vector_field(plant, x[0], x[1], x[2] * P_SCALE, u_v, t, p_b)
    return (d[0], d[1]) + tuple(v / P_SCALE for v in d[2:])
