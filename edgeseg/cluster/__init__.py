"""Offline work over many recordings on a Ray cluster: ``edgeseg run --bags`` and
``edgeseg eval --data`` with several datasets.

No scheduler of our own: Ray places the tasks, restarts a task whose worker process died
(``max_retries``) and runs the same on a laptop (``--cluster local``), a local test cluster
and an existing cluster (``ray://HOST:PORT``). This package only cuts the work into tasks and
puts the results together:

- ``inputs``: ``GLOB|LIST`` arguments → paths; one output name per input;
- ``connect``: the Ray session of ``--cluster`` (Ray is the ``[cluster]`` extra, imported only
  here);
- ``executor``: tasks on Ray, or one after another in this process (the same code path);
- ``tasks``: what a worker runs: a bag or a part of one, a merge of parts, a part of a
  dataset's frames; the model is loaded once per worker process;
- ``manifest``: which outputs are done (atomic JSON), so an interrupted job resumes;
- ``fleet_run`` / ``fleet_eval``: the drivers, with their summaries.
"""
