"""rlnav's build backend: hatchling's, after saying plainly when the Python is not 3.12
(:mod:`rlnav_python_check`)."""

from rlnav_python_check import check_python

check_python()

from hatchling.build import *  # noqa: E402,F403
