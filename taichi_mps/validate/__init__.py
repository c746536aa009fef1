"""Validation harnesses, one module per case (library code: no argument parsing).

Each ``run(out_dir, execute, ...)`` writes ``report.md``, CSVs and plots into ``out_dir``;
``execute(scene, run_dir) -> summary`` runs one scene (the application passes its run
loop, :func:`taichi_mps.app.runner.run_quiet`), so the harnesses depend on nothing above
the scene layer.  ``python -m taichi_mps validate`` is :mod:`taichi_mps.app.validate_cmd`.
"""
