"""One unit of a suite as its own process: ``python -m rlnav.cli.child ARGS`` is ``rlnav
ARGS`` that dies with the process that started it (a ``kill -9`` of ``rlnav suite`` leaves no
training behind; the next ``rlnav suite`` resumes it)."""

import sys

from rlnav.core.process_env import die_with_parent

if __name__ == "__main__":
    die_with_parent()
    from rlnav.cli import console_script

    sys.exit(console_script())
