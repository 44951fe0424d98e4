"""Each claim's verdict is computed by code: a trajectory that satisfies it passes, one that
violates it fails."""

import math

import numpy as np
import pytest

from ehaarm import _claims as C

DEG = math.pi / 180
T1 = 20.0


def traj(err_deg=0.5, u_amp=10.0, u0=0.0, t_end=T1, umax=math.inf, f_err=0.0):
    """A synthetic run: error err_deg sin(t), current u_amp sin(3t) + a start-up spike u0."""
    t = np.arange(0.0, t_end + 1e-9, 0.01)
    rho = (0.95 - 0.02) * np.exp(-0.5 * t) + 0.02
    e = np.stack([err_deg * np.sin(t), -err_deg * np.cos(t)], 1) * DEG
    u = (
        np.stack([u_amp * np.sin(3 * t), u_amp * np.cos(3 * t)], 1)
        + u0 * np.exp(-t / 0.05)[:, None]
    )
    F = np.stack([10 + 3 * np.sin(t), 2 * np.cos(t)], 1)
    return {
        "t": t,
        "e": e,
        "bound_lo": -100 * DEG * rho[:, None] * np.ones((1, 2)),
        "bound_hi": 100 * DEG * rho[:, None] * np.ones((1, 2)),
        "u": np.clip(u, -umax, umax),
        "u_cmd": u,
        "F_true": F,
        "F_hat": F * (1 + f_err),
    }


def test_claim1():
    assert C.claim1(traj(3.0, u0=150), traj(0.5), T1, 10.0).reproduced
    assert not C.claim1(traj(3.0, u0=50), traj(0.5), T1, 10.0).reproduced  # PID start-up too small
    assert not C.claim1(traj(3.0, u0=150), traj(2.5), T1, 10.0).reproduced  # ANNC error too big
    assert not C.claim1(traj(0.3, u0=150), traj(0.5), T1, 10.0).reproduced  # PID better than ANNC
    # a PID run that stopped early proves nothing about its steady error
    assert not C.claim1(traj(3.0, u0=150, t_end=3.0), traj(0.5), T1, 10.0).reproduced


def test_claim2():
    assert C.claim2(traj(0.5, u_amp=30), traj(0.5, u_amp=5), T1).reproduced
    assert not C.claim2(traj(0.5, u_amp=30), traj(1.5, u_amp=5), T1).reproduced
    assert not C.claim2(traj(0.5, u_amp=15), traj(0.5, u_amp=5), T1).reproduced  # TBC below 20 mA
    assert not C.claim2(traj(0.5, u_amp=30), traj(0.5, u_amp=40), T1).reproduced  # ANNC larger
    c = C.claim2(traj(0.5, u_amp=30), traj(0.5, u_amp=5, t_end=3.0), T1)
    assert not c.reproduced and not c.checks[3].passed  # truncated ANNC run: no current verdict


def test_claim3():
    tbc = traj(0.5, u_amp=30, umax=20)
    assert C.claim3(tbc, traj(0.5, u_amp=5, umax=20), T1, 20).reproduced
    assert not C.claim3(
        traj(0.5, u_amp=30, umax=20, t_end=1.4), traj(0.5, u_amp=5), T1, 20
    ).reproduced
    assert not C.claim3(
        traj(0.5, u_amp=15, umax=20), traj(0.5, u_amp=5), T1, 20
    ).reproduced  # no saturation
    big = traj(0.5, u_amp=5)
    big["e"][500, 0] = 10.0  # one instant outside the envelope
    assert not C.claim3(tbc, big, T1, 20).reproduced


def test_claim4():
    assert C.claim4({"mse_heldout": [0.05, 0.12]}).reproduced
    assert not C.claim4({"mse_heldout": [0.05, 0.2]}).reproduced
    assert not C.claim4(None).reproduced


def test_claim5():
    assert C.claim5(traj(f_err=0.05), 10.0).reproduced
    assert not C.claim5(traj(f_err=0.5), 10.0).reproduced


def test_claim6():
    assert C.claim6({"bench-a": traj(3.0), "bench-b": traj(2.0)}, T1, 10.0).reproduced
    assert not C.claim6({"bench-a": traj(3.0), "bench-b": traj(5.0)}, T1, 10.0).reproduced
    assert not C.claim6({"bench-a": traj(1.0, t_end=8.0)}, T1, 10.0).reproduced


@pytest.mark.parametrize("claim", range(1, 7))
def test_json_shape(claim):
    fn = {
        1: lambda: C.claim1(traj(), traj(), T1, 10),
        2: lambda: C.claim2(traj(), traj(), T1),
        3: lambda: C.claim3(traj(), traj(), T1, 20),
        4: lambda: C.claim4(None),
        5: lambda: C.claim5(traj(), 10),
        6: lambda: C.claim6({"b": traj()}, T1, 10),
    }[claim]
    d = fn().to_json()
    assert (
        d["id"] == claim
        and isinstance(d["reproduced"], bool)
        and d["text"]
        and isinstance(d["measured"], dict)
    )
