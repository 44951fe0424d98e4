"""The ``ehaarm`` command's entry point, outside the package so that it runs before equinox is
imported.

Equinox's runtime checks (``eqx.error_if``) are host callbacks by default, and JAX never writes
a program with a host callback to its persistent compilation cache: the adaptive path's rollout
holds two (diffrax's checks that the saved times increase and lie in [0, t1]), so every command
would compile it anew. The command runs with ``EQX_ON_ERROR=nan`` (unless the environment sets
it), which turns those checks into values instead of callbacks; both hold by construction of
the grid (``linspace(0, t1, n + 1)`` with t1 > 0 and n >= 1, checked on the host by
``whole_steps`` before anything is traced), so no error is lost and every program is cached.
A library user who wants the same sets ``EQX_ON_ERROR=nan`` before importing ehaarm.
"""

import os

os.environ.setdefault("EQX_ON_ERROR", "nan")


def main(argv=None) -> int:
    """Run the command line (``ehaarm._cli.main``) with the setting above."""
    # imported here, after the setting: equinox reads it once, when it is first imported
    from ehaarm._cli import main as cli_main

    return cli_main(argv)
