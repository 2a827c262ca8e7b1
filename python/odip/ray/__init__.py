"""odip on Ray (``pip install odip[ray]``): studies of many runs beyond one machine.

The core package never imports Ray; this subpackage does, on import.

* :func:`sweep` runs a grid of ``odip.run`` calls (presets × seeds × grasp policies) as
  Ray Tune trials, each in its own run folder with its own thread limits, and writes a
  summary table and plot. A sweep called again with the same ``out`` resumes: finished
  trials return at once from their databases, interrupted ones go on where they stopped.

* :class:`jobs.RayJobs` runs one ``odip.run`` on the cluster (``odip.run(...,
  executor="ray")``): its GORs on cell actors, its training jobs as Ray tasks, the
  database in the driver; the same bits as a local run, inputs shipped once, a task
  whose worker dies retried.
"""

from __future__ import annotations

from odip.ray.jobs import RayJobs
from odip.ray.sweep import SweepResult, Trial, summarize, sweep, trial_name

__all__ = ["sweep", "summarize", "SweepResult", "Trial", "trial_name", "RayJobs"]
