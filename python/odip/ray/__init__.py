"""odip on Ray (``pip install odip[ray]``): studies of many runs beyond one machine.

The core package never imports Ray; this subpackage does, on import.

* :func:`sweep` runs a grid of ``odip.run`` calls (presets × seeds × grasp policies) as
  Ray Tune trials, each in its own run folder with its own thread limits, and writes a
  summary table and plot. A sweep called again with the same ``out`` resumes: finished
  trials return at once from their databases, interrupted ones go on where they stopped.

* :class:`jobs.RayJobs` runs the training jobs of one ``odip.run`` as Ray tasks
  (``odip.run(..., executor="ray")``): the same bits as a local run, inputs shipped once,
  a task whose worker dies retried.

What is not here yet (issue 35): the main job's GOR collection on cell actors; the
driver's cell collects every GOR.
"""

from __future__ import annotations

from odip.ray.jobs import RayJobs
from odip.ray.sweep import SweepResult, Trial, summarize, sweep, trial_name

__all__ = ["sweep", "summarize", "SweepResult", "Trial", "trial_name", "RayJobs"]
