"""rlnav: which way of learning monocular obstacle avoidance works best?

Importing rlnav registers the Gymnasium envs ``rlnav/Corridor-v0``, ``rlnav/Office-v0``,
``rlnav/Clutter-v0``, ``rlnav/Mixed-v0`` and ``rlnav/Building-v0``. This package imports no torch.
"""

import os

from gymnasium.envs.registration import register, registry

# numba would vectorise rlnav's compiled math with Intel's SVML where that library is installed,
# whose loops are chosen per CPU; rlnav's worlds and frames must not depend on it
# (docs/reproducibility.md). Too late where numba was imported first: `rlnav doctor` shows it.
os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")

__version__ = "0.1.0"

ENV_IDS = {
    "corridor": "rlnav/Corridor-v0",
    "office": "rlnav/Office-v0",
    "clutter": "rlnav/Clutter-v0",
    "mixed": "rlnav/Mixed-v0",
    "building": "rlnav/Building-v0",
}

for _family, _env_id in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point="rlnav.sim.env:NavEnv", kwargs={"family": _family})
