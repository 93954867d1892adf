"""The one check rlnav's build backend makes before hatchling runs (no imports beyond sys).

pip reads a project's ``requires-python`` only once it has resolved the dependencies, so under
Python 3.11 ``pip install .`` first fails on a LeRobot version ("No matching distribution found
for lerobot") and never names Python. Building the metadata comes before that, under the
interpreter pip installs for: the build says what is wrong in one line first.
"""

import sys

REQUIRED = (3, 12)


def check_python(version: tuple[int, ...] = tuple(sys.version_info[:3])) -> None:
    """Raise SystemExit with one line naming the Python rlnav needs unless ``version`` is 3.12."""
    if tuple(version[:2]) != REQUIRED:
        found = ".".join(str(v) for v in version)
        raise SystemExit(
            f"rlnav needs Python 3.12 (pyproject.toml: requires-python >=3.12,<3.13); this is "
            f"Python {found} at {sys.executable}. Run pip with a Python 3.12, e.g. "
            "`python3.12 -m pip install .`, or `uv run` (it picks 3.12 from .python-version)"
        )
