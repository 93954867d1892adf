"""Labelled datasets: collection in rlnav worlds, the on-disk format, statistics, RGB-D import."""
