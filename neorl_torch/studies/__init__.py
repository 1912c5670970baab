"""Comparison studies: many runs of several arms, run resumably in worker processes, then reported.

Map: :mod:`~neorl_torch.studies.spec` reads and checks a study config
(:class:`~neorl_torch.studies.spec.StudySpec`, its arms; :mod:`~neorl_torch.studies.grid` expands
an arm's parameter grid); :mod:`~neorl_torch.studies.arms` is the
arm registry (every learner kind's runner and parameter check, and the cost model that orders
chunks); :mod:`~neorl_torch.studies.neorl_arm` is the neoRL arm (WaterWorld and the water maze);
:mod:`~neorl_torch.studies.runner` plans the chunks and runs them in local worker processes
(:mod:`~neorl_torch.studies.worker` is their start) or as Ray tasks
(:mod:`~neorl_torch.studies.ray_backend`);
:mod:`~neorl_torch.studies.runs` writes and reads the per-run files;
:mod:`~neorl_torch.studies.report` writes the tables and :mod:`~neorl_torch.studies.plots` the
figure. Layer 5, the top but for the CLI: it may import every layer below, the baselines included.
"""
