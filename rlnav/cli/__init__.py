"""The ``rlnav`` command, one module per command group (``rlnav.cli.main`` builds the parser)."""

from rlnav.cli.main import build_parser, main

__all__ = ["build_parser", "console_script", "main"]


def console_script() -> int:
    """The ``rlnav`` command's entry point: :func:`main` in a process of its own, which ends
    without the interpreter's last garbage collections."""
    from rlnav.core.process_env import skip_collections_at_exit

    skip_collections_at_exit()
    return main()
