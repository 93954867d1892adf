"""Closed-loop and offline evaluation: episodes, summaries with intervals, figures."""
