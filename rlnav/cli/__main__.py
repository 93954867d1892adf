"""``python -m rlnav.cli``: the ``rlnav`` command."""

import sys

from rlnav.cli.main import main

sys.exit(main())
