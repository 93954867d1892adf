"""``python -m rlnav.cli``: the ``rlnav`` command."""

import sys

from rlnav.cli.main import main
from rlnav.core.process_env import skip_collections_at_exit

skip_collections_at_exit()
sys.exit(main())
