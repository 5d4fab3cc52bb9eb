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
def test_write_file_is_the_file_xarray_writes(run, tmp_path, chunk):
    result, scenario = run
    rec = synthetic_record(7, scenario.n_agents)
    version = result.metrics["flotilla_version"]

    ref = to_dataset(rec, scenario, result.metrics, version)
    enc = encoding(ref)
    enc.update({name: {"chunksizes": (chunk,) + ref[name].shape[1:]} for name in ref.data_vars})
    enc["time"] = {"chunksizes": (chunk,), "_FillValue": None}
    for_file(ref).to_netcdf(tmp_path / "xarray.nc", engine="netcdf4", format="NETCDF4",
                            unlimited_dims=["time"], encoding=enc)
    write_file(tmp_path / "direct.nc", rec, scenario, result.metrics, version, chunk)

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
    import xarray as xr

    xr.testing.assert_identical(streamed.dataset.drop_attrs(), result.dataset.drop_attrs())
    streamed.close()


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
