"""The command-line interface: one module per command and the options they share."""

from ._main import main as main
