"""rlnav's five-primitive policy as a LeRobot policy plugin (type ``rlnav_bc``).

Importing this package registers :class:`RlnavBCConfig` with LeRobot's policy registry, so that
LeRobot's own factories (``make_policy``, ``get_policy_class``, ``make_pre_post_processors``) and
its unmodified ``lerobot-train`` find it::

    lerobot-train --policy.discover_packages_path=rlnav.lerobot_policy --policy.type=rlnav_bc ...

LeRobot resolves the policy class (``modeling_rlnav_bc.RlnavBCPolicy``) and the processor factory
(``processor_rlnav_bc.make_rlnav_bc_pre_post_processors``) from the config's module name.
"""

import logging
import os
import warnings

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may reach a hub
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")  # rlnav shows its own bars
warnings.filterwarnings("ignore", message="Cannot enable progress bars")
# rlnav stores images, never videos: LeRobot's probe for a video decoder (torchcodec needs
# FFmpeg's shared libraries) would print a long traceback on every start where they are absent.
logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
# A corrupt parquet file becomes rlnav's one-line error; the datasets library would log it too.
logging.getLogger("datasets.packaged_modules.parquet.parquet").setLevel(logging.CRITICAL)

from rlnav.lerobot_policy.configuration_rlnav_bc import RlnavBCConfig  # noqa: E402

__all__ = ["RlnavBCConfig"]
