"""``no_gc_pauses``: the cyclic garbage collector held off while a process's control loop runs.

Shared by the firmware's and the plant's process loops (firmware.common.process_loop,
plant_sim.common.process_loop), which may not import each other: one copy here, in the only package both
import, rather than two to keep in step (it is runtime plumbing, not part of the bench's model mismatch).
"""

from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def no_gc_pauses():
    """Keep the cyclic garbage collector out of the loop.

    Its full collections walk every object the run has recorded so far and grow to 100 ms and more,
    longer than the firmware's sensor timeout. The loop makes no reference cycles (tuples of numbers),
    so reference counting frees everything; what exists before the loop is frozen out of later scans.
    """
    gc.collect()
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
