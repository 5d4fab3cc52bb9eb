"""Studies at scale: sweeps of scenario keys over methods and seeds, and gain tuning.

- :func:`sweep` / :func:`resume_sweep` (``flotilla sweep STUDY.toml --out DIR``): one run per
  point x method x seed of a study file, on this machine (the compiled batch on all cores)
  or on a Dask cluster, each point written as it finishes, resumable after a kill; the
  results are ``DIR/study.nc`` (one labelled xarray Dataset), ``summary.csv``, ``runs.csv``
  and figures.
- :func:`tune` (``flotilla tune TUNE.toml --out DIR``): CMA-ES over named gains, each
  generation one batch, with a comparison of the tuned and the scenario's gains on held-out
  seeds.

File formats, layout and examples: ``docs/studies.md``. Importing this package does not import
dask, cmaes or xarray; they are imported when a sweep or a tuning runs.
"""

from .spec import Study, StudyError, Tune, load_study, load_tune

_LAZY = {"sweep": "sweeps", "resume_sweep": "sweeps", "SweepResult": "sweeps",
         "tune": "tuning", "TuneResult": "tuning", "load_study_result": "outputs"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flotilla.studies' has no attribute {name!r}")


__all__ = ["Study", "StudyError", "Tune", "load_study", "load_tune", "sweep", "resume_sweep",
           "SweepResult", "tune", "TuneResult", "load_study_result"]
