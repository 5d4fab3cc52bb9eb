"""A streamed run writes result.nc with netCDF4 alone (flotilla.dataset.write_file, no
xarray): the file must be the one xarray writes from the same samples (to_dataset, for_file,
to_netcdf with encoding()), structure and bytes of every value alike; and a run that needs
only its metrics does not import xarray."""

import subprocess
import sys

import netCDF4
import numpy as np
import pytest

import flotilla
from flotilla.dataset import encoding, for_file, to_dataset, write_file


def describe(path) -> dict:
    """Everything a reader of the file sees: format, dimensions (in order, size, unlimited),
    variables (in order: dtype, dimensions, chunking, filters, attributes with their types,
    the bytes of the values) and global attributes (in order, with their types)."""
    def attrs(obj):
        out = []
        for k in obj.ncattrs():
            v = obj.getncattr(k)
            out.append((k, type(v).__name__, np.asarray(v).dtype.str, np.asarray(v).tobytes()))
        return out

    with netCDF4.Dataset(path) as nc:
        return {
            "format": nc.data_model,
            "dims": [(d.name, d.size, d.isunlimited()) for d in nc.dimensions.values()],
            "vars": [(name, v.dtype.str, v.dimensions, v.chunking(), v.filters(), attrs(v),
                      np.asarray(v[:]).tobytes()) for name, v in nc.variables.items()],
            "attrs": attrs(nc),
        }


@pytest.fixture(scope="module")
def run(short_paper):
    raw = flotilla.simulate(short_paper)
    return raw, short_paper


@pytest.fixture(scope="module")
def moving(short_paper):
    """A scenario with moving obstacles (the attribute ``obstacle_motions``)."""
    import copy

    from flotilla.scenario import from_dict

    d = copy.deepcopy(short_paper.given)
    d["obstacle"] = [{"center": [280.0, 190.0], "radius": 10.0},
                     {"center": [280.0, 110.0], "radius": 10.0, "velocity": [0.0, 0.5]}]
    return from_dict(d, name="moving")


def synthetic_record(n_save: int, n: int, seed: int = 0):
    """A Record of random samples with the engine's shapes (new_record's), NaNs and
    infinities among them: the writer's job is the layout and the bytes, not the physics."""
    from flotilla.engine.layout import Record

    rng = np.random.default_rng(seed)
    shapes = {"time": (n_save,), "funnel": (n_save,), "vsp_position": (n_save, n, 2),
              "vsp_velocity": (n_save, n, 2), "weight_norm": (n_save, n),
              "integrals": (n_save, n, 4)}
    fields = {k: rng.standard_normal(shapes.get(k, (n_save, n, 3))) for k in Record._fields}
    fields["time"] = np.arange(n_save) * 0.1
    fields["pose"][1, 0, 2] = np.nan
    fields["control"][2, 1, 0] = np.inf
    return Record(**fields)


@pytest.mark.parametrize("chunk", [3, 201])
@pytest.mark.parametrize("case", ["completed", "failed", "moving obstacles"])
def test_write_file_is_the_file_xarray_writes(run, moving, tmp_path, chunk, case):
    result, scenario = run
    metrics = dict(result.metrics)
    if case == "failed":
        metrics.update(status="failed", failure={"kind": "diverged", "agent": 3, "axis": None,
                                                 "time": 1.25, "message": "état non fini"})
    if case == "moving obstacles":
        scenario = moving
    rec = synthetic_record(7, scenario.n_agents)
    version = metrics["flotilla_version"]

    ref = to_dataset(rec, scenario, metrics, version)
    enc = encoding(ref)
    enc.update({name: {"chunksizes": (chunk,) + ref[name].shape[1:]} for name in ref.data_vars})
    enc["time"] = {"chunksizes": (chunk,), "_FillValue": None}
    for_file(ref).to_netcdf(tmp_path / "xarray.nc", engine="netcdf4", format="NETCDF4",
                            unlimited_dims=["time"], encoding=enc)
    write_file(tmp_path / "direct.nc", rec, scenario, metrics, version, chunk)

    want, got = describe(tmp_path / "xarray.nc"), describe(tmp_path / "direct.nc")
    assert got["format"] == want["format"]
    assert got["dims"] == want["dims"]
    assert got["attrs"] == want["attrs"]
    assert [v[0] for v in got["vars"]] == [v[0] for v in want["vars"]]
    for g, w in zip(got["vars"], want["vars"]):
        assert g == w, g[0]
    # and the values are the run's: a variable checked against the record itself
    with netCDF4.Dataset(tmp_path / "direct.nc") as nc:
        np.testing.assert_array_equal(nc["heading"][:], rec.pose[..., 2])


def test_a_streamed_run_matches_the_same_run_in_memory(run, tmp_path):
    result, scenario = run
    streamed = flotilla.simulate(scenario, out=tmp_path / "s")
    assert streamed._dataset is None  # read on first use
    import pickle

    import xarray as xr

    copy = pickle.loads(pickle.dumps(streamed))  # a result not read yet pickles (processes)
    xr.testing.assert_identical(copy.dataset, result.dataset)

    xr.testing.assert_identical(streamed.dataset, result.dataset)  # attributes too
    streamed.close()


def test_a_result_whose_file_was_replaced_or_removed_is_not_read(run, tmp_path):
    """The dataset of a streamed result is read on first use: from the file the run wrote,
    or not at all (a resume or another run into the folder replaces the file)."""
    import shutil

    from flotilla.errors import ResultError

    _, scenario = run
    a = flotilla.simulate(scenario, out=tmp_path / "a")
    b = flotilla.simulate(scenario, out=tmp_path / "b")
    shutil.copy(tmp_path / "a" / "result.nc", tmp_path / "copy.nc")
    (tmp_path / "copy.nc").replace(tmp_path / "a" / "result.nc")  # same bytes, another file
    with pytest.raises(ResultError, match="replaced since the run wrote it"):
        a.dataset
    (tmp_path / "b" / "result.nc").unlink()
    with pytest.raises(ResultError, match="removed since the run wrote it"):
        b.dataset


def test_flotilla_run_does_not_import_xarray(tmp_path):
    code = ("import sys; from flotilla.cli import main\n"
            f"rc = main(['run', 'paper', '--duration', '1', '--quiet', '--out', "
            f"{str(tmp_path / 'r')!r}])\n"
            "assert rc == 0, rc\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('xarray', 'pandas', 'dask', 'matplotlib')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]", out
    assert (tmp_path / "r" / "result.nc").exists()


def _held_elsewhere() -> bool:
    """Whether flotilla.files.HDF5_LOCK is held by another thread than a new one."""
    import threading

    from flotilla.files import HDF5_LOCK

    got = []

    def probe():
        ok = HDF5_LOCK.acquire(blocking=False)
        got.append(ok)
        if ok:
            HDF5_LOCK.release()

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return not got[0]


def test_every_hdf5_access_of_flotilla_holds_the_lock(tmp_path, monkeypatch):
    """netCDF4 releases the GIL and HDF5 is not thread-safe: every netCDF file flotilla opens
    (a streamed run's result.nc through netCDF4 alone; the dataset read back, Result.save
    and flotilla.load through xarray) is opened while files.HDF5_LOCK is held; hdf5_lock()
    nests (xarray's lock is taken once)."""
    import xarray.backends.netCDF4_ as backend
    import xarray.backends.writers as writers

    from flotilla.files import hdf5_lock

    opened = []
    real = netCDF4.Dataset

    def probe(*args, **kwargs):  # a function returning the real object: a subclass of the
        opened.append(("netCDF4", _held_elsewhere()))  # extension type breaks its __dealloc__
        return real(*args, **kwargs)

    real_open = backend.NetCDF4DataStore.open

    def store_probe(*args, **kwargs):
        opened.append(("xarray", _held_elsewhere()))
        return real_open(*args, **kwargs)

    s = flotilla.load_scenario("paper").with_value("simulation.duration", 0.5)
    with monkeypatch.context() as m:  # flotilla's netCDF4 calls (xarray checks isinstance)
        m.setattr(netCDF4, "Dataset", probe)
        r = flotilla.simulate(s, out=tmp_path / "run")
    monkeypatch.setattr(backend.NetCDF4DataStore, "open", store_probe)
    monkeypatch.setitem(writers.WRITEABLE_STORES, "netcdf4", store_probe)
    r.dataset
    r.save(tmp_path / "saved")
    flotilla.load(tmp_path / "saved")
    kinds = [k for k, _ in opened]
    assert kinds.count("netCDF4") >= 2 and kinds.count("xarray") >= 3, opened
    assert all(held for _, held in opened), opened
    with hdf5_lock(), hdf5_lock():  # nested, with xarray loaded: no deadlock
        assert _held_elsewhere()
    assert not _held_elsewhere()
