"""Sweeps on Ray Tune: grid or random search over the training config, seeds included.

``load_sweep(path)`` reads and checks a sweep file, ``run_sweep(spec)`` runs or resumes it
(``bearingrl sweep``), ``write_sweep_report(sweep_dir)`` writes its table and figures
(``bearingrl sweep-report``). See ``docs/sweeps.md``.
"""

from bearingrl.sweep.spec import SweepError, SweepSpec, load_sweep, parse_sweep

__all__ = ["SweepError", "SweepSpec", "load_sweep", "parse_sweep"]
