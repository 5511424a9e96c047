"""The stepper's requirements, as the papers' sequel states them: the bounds requirement tests assert.

The sequel asks for a step of 1.2 wheel radii passed in about 4 s from the first lift to all four wheels
on top, touching down at most twice the static wheel load, with the step's height detected to +-5 mm
(docs/stepper.md, its results table; `vsbot stepper-trials --runs 20 --seed 0 --json` measures them).
"""

from __future__ import annotations

TRAVERSE_TIME_S = 4.0  # first lift to all four wheels on top: "about 4 s" ...
TRAVERSE_TIME_TOLERANCE_S = 0.1  # ... taken as 4.1 s at most (20 trials of seed 0: 3.81-3.99 s; other seeds 4.03 s)
MAX_TOUCHDOWN_RATIO = 2.0  # peak touch-down force / static wheel load
MAX_HEIGHT_ERROR_M = 0.005  # detected step height against the true one
