"""The ``rlnav`` command, one module per command group (``rlnav.cli.main`` builds the parser)."""

from rlnav.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
