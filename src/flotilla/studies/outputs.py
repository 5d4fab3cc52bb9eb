"""Writing a finished study's files: ``study.nc``, ``summary.csv``, ``runs.csv`` and
``figures/``, each through a temporary file and a rename."""

from __future__ import annotations

from pathlib import Path

from ..files import HDF5_LOCK, atomic_write


def write_outputs(study, folder, figures: bool = True):
    """Assemble the Dataset from the point files and write the study's files; returns the
    Dataset."""
    from .tables import assemble, runs_table, summary

    ds = assemble(study, folder)
    out = folder.out
    with HDF5_LOCK:  # flotilla.files: one HDF5 access at a time in this process
        atomic_write(out / "study.nc", lambda tmp: ds.to_netcdf(tmp, engine="netcdf4",
                                                               format="NETCDF4"))
    atomic_write(out / "summary.csv", lambda tmp: summary(ds).to_csv(tmp, index=False))
    atomic_write(out / "runs.csv", lambda tmp: runs_table(ds).to_csv(tmp, index=False))
    if figures:
        from .figures import study_figures

        study_figures(ds, out / "figures")
    return ds


def load_study_result(path: str | Path):
    """The Dataset of a study's ``study.nc`` (a folder or the file), loaded into memory."""
    import xarray as xr

    path = Path(path)
    if path.is_dir():
        path = path / "study.nc"
    with HDF5_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()
