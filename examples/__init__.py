"""Runnable examples: the library on robots other than the simulated DVSA arm (``python -m examples.<name>``)."""
