"""``python -m rlnav.cli``: the ``rlnav`` command."""

import sys

from rlnav.cli import console_script

sys.exit(console_script())
