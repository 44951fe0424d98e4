"""Where the test suite's time goes: its compilations, per test and per module.

A pytest plugin and its report. Run the suite with it (each xdist worker writes one file):

    EHAARM_CENSUS=DIR PYTHONPATH=scripts python -m pytest -q -n 2 -m "not slow" \
        -p suite_census --durations=30

then summarise:

    python scripts/suite_census.py DIR [--durations FILE]

The plugin listens to JAX's monitoring events in the test processes (not in the command-line
subprocesses some tests start): each compilation's tracing, lowering and XLA seconds (XLA's:
or the load from the persistent cache, where it hits), and the cache's hits and misses, under
the test that was running. The report gives the
totals, the compilations under 0.5 s of XLA (most of them single operations run outside jit,
compiled once per shape and process), and per module and per test the seconds of each part;
``--durations FILE`` (pytest's output with ``--durations``) adds each test's wall time beside
its compile time. Use an empty test cache (``EHAARM_TEST_JAX_CACHE``) for the cold suite.
"""

import argparse
import collections
import glob
import json
import os
import re

_PARTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "xla",
}
_current = {"id": "<collection>"}
_rows: list = []


def _on_duration(event, duration, **_):
    part = _PARTS.get(event)
    if part is not None:
        _rows.append((_current["id"], part, duration))


def _on_event(event, **_):
    if event.startswith("/jax/compilation_cache/cache_"):
        _rows.append((_current["id"], event.rsplit("/", 1)[1], 0.0))


def pytest_configure(config):
    if os.environ.get("EHAARM_CENSUS"):
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)


def pytest_runtest_setup(item):
    _current["id"] = item.nodeid


def pytest_runtest_call(item):
    _current["id"] = item.nodeid


def pytest_runtest_teardown(item):
    _current["id"] = item.nodeid


def pytest_sessionfinish(session):
    out = os.environ.get("EHAARM_CENSUS")
    if out:
        os.makedirs(out, exist_ok=True)
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(os.path.join(out, f"{worker}.json"), "w") as f:
            json.dump(_rows, f)


def _durations(path) -> dict:
    """Test id -> seconds (setup, call and teardown) from pytest's --durations lines."""
    seen: dict = collections.Counter()
    pattern = re.compile(r"\s*([\d.]+)s (?:call|setup|teardown)\s+(\S+)")
    for line in open(path):
        m = pattern.match(line)
        if m:
            seen[m.group(2)] += float(m.group(1))
    return seen


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="the EHAARM_CENSUS folder of a suite run")
    ap.add_argument("--durations", default=None, help="pytest's output with --durations")
    ap.add_argument("--top", type=int, default=25, help="tests listed (default 25)")
    a = ap.parse_args()
    rows = [r for f in glob.glob(os.path.join(a.folder, "*.json")) for r in json.load(open(f))]
    if not rows:
        raise SystemExit(f"no census in {a.folder}: run the suite with EHAARM_CENSUS set")
    total, count = collections.Counter(), collections.Counter()
    per_module, per_test = (collections.defaultdict(collections.Counter) for _ in range(2))
    for test, part, secs in rows:
        total[part] += secs
        count[part] += 1
        for table, key in ((per_module, test.split("::")[0]), (per_test, test)):
            table[key][part] += secs
            if part == "xla":
                table[key]["n"] += 1
    small = [s for _, part, s in rows if part == "xla" and s < 0.5]
    print(
        f"{count['xla']} compilations: XLA {total['xla']:.1f} s, tracing {total['trace']:.1f} s, "
        f"lowering {total['lower']:.1f} s (summed over the workers); persistent cache: "
        f"{count['cache_hits']} hits, {count['cache_misses']} misses"
    )
    print(f"{len(small)} of them under 0.5 s of XLA, {sum(small):.1f} s together")

    def table(rows, label, top=None, wall=None):
        print(f"\n{label:60s} {'XLA':>7s} {'trace':>7s} {'lower':>7s} {'n':>5s}" + (
            f" {'wall':>7s}" if wall else ""))  # fmt: skip
        order = sorted(
            rows.items(), key=lambda kv: -(kv[1]["xla"] + kv[1]["trace"] + kv[1]["lower"])
        )
        for key, c in order[:top]:
            extra = f" {wall.get(key, 0.0):7.1f}" if wall else ""
            print(
                f"{key[:60]:60s} {c['xla']:7.1f} {c['trace']:7.1f} {c['lower']:7.1f} {c['n']:5d}{extra}"
            )

    table(per_module, "module")
    table(per_test, "test", a.top, _durations(a.durations) if a.durations else None)


if __name__ == "__main__":
    main()
