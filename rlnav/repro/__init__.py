"""Reproducibility across machines: golden digests of every layer and ``rlnav doctor``."""
