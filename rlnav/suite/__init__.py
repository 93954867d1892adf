"""Suites: a comparison as data (``results/<suite>/suite.yaml``), run by ``rlnav suite``.

``spec`` reads and checks the suite file, ``plan`` resolves it into content-addressed units,
``execute`` runs them (locally or on Ray) and evaluates what the episode store (``store``)
lacks, ``leaderboard`` ranks the policies from the store, ``estimate`` is ``--dry-run``'s
time model.
"""


class SuiteError(RuntimeError):
    """A unit of a suite failed; the message names it and its log (``rlnav suite`` prints it
    in one line and exits 1, the finished units kept)."""
