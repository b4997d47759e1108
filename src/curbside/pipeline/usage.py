"""What a job reports of the process it ran in: the tile jobs (:mod:`curbside.pipeline.worker`) and the
bucketing jobs (:mod:`curbside.pipeline.spill`) both hand it back, so a run can add up each
process's CPU once, start-up included."""
from __future__ import annotations

import os
import time


def process_usage() -> tuple[int, float]:
    """(pid, CPU seconds this process has used since it started)."""
    return os.getpid(), time.process_time()
