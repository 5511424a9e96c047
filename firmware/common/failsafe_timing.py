"""The failsafe parameters (protocol/params.py ``FS_*``) as a node's timing: one mapping for both vehicles.

Either node's timing (firmware.wmr.node.FirmwareTiming, firmware.stepper.node.StepperTiming) has the same
four fields; the vehicles apply a full parameter set, ``vsbot replay --set`` only the names it is given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TypeVar

T = TypeVar("T")

# parameter name -> the timing field it sets
FAILSAFE_FIELDS = {
    "FS_SENSOR_TO": "sensor_timeout_s",  # real time: silence of the sensor frames [s]
    "FS_LOCK_TO": "lockstep_sensor_timeout_s",  # lockstep: the same [s]
    "FS_SENSOR_TICKS": "sensor_fault_ticks",  # ticks with stale sensor frames (a whole number)
    "FS_LAG_TICKS": "max_unanswered_ticks",  # unanswered plant ticks within 1 s (a whole number)
}
_WHOLE = frozenset({"sensor_fault_ticks", "max_unanswered_ticks"})


def with_failsafe_params(timing: T, values: Mapping[str, float]) -> T:
    """``timing`` with those of the FS_* parameters that ``values`` holds (the same object when none)."""
    changes = {
        field: round(values[name]) if field in _WHOLE else values[name]
        for name, field in FAILSAFE_FIELDS.items()
        if name in values
    }
    return dataclasses.replace(timing, **changes) if changes else timing
