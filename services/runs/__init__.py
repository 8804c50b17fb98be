"""Runs without messaging and what is made of a run folder: the in-process search loop
(:mod:`~services.runs.local`), baseline planners on the same world
(:mod:`~services.runs.baseline`), the run-folder writer (:mod:`~services.runs.run_folder`),
its plots, ``explain`` and ``report``, and the progress bar."""
