"""Algorithms that exist only to show how one is added (``docs/extending.md``)."""
