"""The two engines that integrate a closed loop, by the one name every function, command and
file uses for each: ``"fixed"``, the fixed-step methods of the sweep's fast loop (batched, ck45
at 1/1200 s by default), and ``"adaptive"``, diffrax with step-size control (``simulate``)."""

from .._errors import SpecError, template_text

ENGINES = ("fixed", "adaptive")
"""The engine names: ``"fixed"`` (fixed-step, the sweep's loop) and ``"adaptive"`` (diffrax)."""


def check_engine(engine: str) -> str:
    """``engine`` if it names an engine of :data:`ENGINES`, else an :class:`EhaarmError`."""
    if engine not in ENGINES:
        raise SpecError(
            "engine",
            f"{{engine}} must be one of {', '.join(ENGINES)}, got {template_text(repr(engine))}",
        )
    return engine
