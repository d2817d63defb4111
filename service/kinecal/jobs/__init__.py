"""Calibration jobs: the :class:`~kinecal.jobs.runner.JobRunner` seam, the embedded local process
pool (:mod:`kinecal.jobs.local`) and the pipeline that runs one job from the store
(:mod:`kinecal.jobs.pipeline`)."""

from .runner import JobRunner, create_runner

__all__ = ["JobRunner", "create_runner"]
