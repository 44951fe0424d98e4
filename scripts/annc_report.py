"""The ANNC with the shipped W(0) beside the TBC on the same runs: envelope, steady errors,
peak applied and commanded currents, and the relative RMS of F_hat - F_true after 10 s.

    python scripts/annc_report.py
"""

import math

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import ehaarm  # noqa: E402

CASES = (("sim-tbc", math.inf), ("sim-uncertain", math.inf), ("sim-uncertain", 20.0))


def f_rel_rms(res, after: float) -> list:
    """Per joint, RMS(F_hat - F_true) / RMS(F_true) over the valid saved times t >= after."""
    s, r = res.signals, res.rollout
    m = np.asarray(r.valid) & (np.asarray(r.ts) >= after)
    if not m.any():
        return [math.nan, math.nan]
    f_hat, f = np.asarray(s.F_hat)[m], np.asarray(s.F_true)[m]
    return (np.sqrt(np.mean((f_hat - f) ** 2, axis=0)) / np.sqrt(np.mean(f**2, axis=0))).tolist()


def main():
    print(
        "| scenario | u_max | controller | status | envelope held | steady max abs e (deg) "
        "| peak applied u (mA) | peak commanded u (mA) | rel. RMS F_hat - F after 10 s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, umax in CASES:
        for ctrl in ("tbc", "annc"):
            res = ehaarm.run_scenario(ehaarm.get_scenario(name), ctrl, umax=umax)
            d = res.summary()
            rel = f_rel_rms(res, 10.0) if ctrl == "annc" else None
            status = d["status"] + ("" if d["status"] == "ok" else f" at {d['t_stop_s']:.3f} s")
            print(
                f"| {name} | {umax:g} | {ctrl.upper()} | {status} | {'yes' if d['envelope_held'] else 'no'} "
                f"| {np.round(d['steady_max_abs_e_deg'], 3).tolist()} | {np.round(d['peak_u_mA'], 1).tolist()} "
                f"| {np.round(d['peak_u_cmd_mA'], 1).tolist()} | {'' if rel is None else np.round(rel, 3).tolist()} |"
            )


if __name__ == "__main__":
    main()
