"""result.nc follows the CF conventions: the IOOS compliance checker (cf:1.10) finds no error
in the file of a single run (streamed and in memory), of a batch, nor in a file of result
format 2 read and upgraded by flotilla.load; every variable has one UDUNITS unit."""

import json
from pathlib import Path

import numpy as np
import pytest

import flotilla
from flotilla.dataset import COMBINED, VARIABLES, stacked

checker = pytest.importorskip("compliance_checker.runner")  # in the test extra
ROOT = Path(__file__).resolve().parent.parent


def cf_report(path, tmp_path) -> dict:
    """The checker's JSON report of one file, and its list of errors (high priority)."""
    from compliance_checker.runner import CheckSuite, ComplianceChecker

    CheckSuite.load_all_available_checkers()
    out = tmp_path / f"{path.parent.name}-cf.json"
    ComplianceChecker.run_checker(str(path), ["cf:1.10"], 0, "normal",
                                  output_filename=str(out), output_format="json")
    report = json.loads(out.read_text())["cf:1.10"]
    return report


def errors(report) -> list:
    return [msg for item in report.get("high_priorities", []) for msg in item.get("msgs", [])]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cf")
    s = flotilla.load_scenario("paper").with_value("simulation.duration", 2.0)
    flotilla.simulate(s, out=d / "streamed")
    flotilla.simulate(s).save(d / "memory")
    flotilla.simulate_batch(s, seeds=[0, 1], out=d / "batch")
    return d


@pytest.mark.parametrize("name", ["streamed", "memory", "batch"])
def test_result_files_pass_the_cf_checker(files, tmp_path, name, capfd):
    report = cf_report(files / name / "result.nc", tmp_path)
    assert errors(report) == [], errors(report)
    assert report["scored_points"] > 0
    # a check that crashed (on string coordinates, say) reports nothing: none may crash
    err = capfd.readouterr().err
    assert "exceptions occurred" not in err, err[-2000:]


def test_the_component_labels_come_back(files):
    ds = flotilla.load(files / "memory")
    assert list(ds.xy.values) == ["x", "y"] and list(ds.uv.values) == ["u", "v"]
    float(ds.position.sel(agent=1, xy="x").isel(time=0))


def test_every_variable_has_one_udunits_unit():
    from cf_units import Unit

    for name, (_, units, long_name, _) in VARIABLES.items():
        assert "," not in units and "(" not in units, name
        Unit(units)  # parses, else ValueError
        assert long_name


def test_stacked_gives_the_old_three_component_arrays(files):
    ds = flotilla.load(files / "memory")
    for whole, (two, one) in COMBINED.items():
        arr = stacked(ds, whole)
        assert arr.dims == ("time", "agent", "axis") and list(arr.axis.values) == ["x", "y", "psi"]
        np.testing.assert_array_equal(arr.values[..., :2], ds[two].values)
        np.testing.assert_array_equal(arr.values[..., 2], ds[one].values)


def test_a_format_2_file_is_read_in_the_current_layout(files, tmp_path):
    """A result.nc as flotilla 0.2 before the CF layout wrote it (mixed [x, y, psi]
    variables): flotilla.load returns the split variables with the same numbers."""
    import xarray as xr

    new = flotilla.load(files / "memory")
    old = xr.Dataset({whole: (("time", "agent", "axis"), stacked(new, whole).values,
                              {"units": "mixed"}) for whole in COMBINED},
                     coords={"time": new.time.values, "agent": new.agent.values,
                             "axis": ["x", "y", "psi"], "xy": ["x", "y"]},
                     attrs={"result_format": 2, "flotilla_version": "0.2.0"})
    for name in ("funnel", "vsp_position", "tracking_iae"):
        old[name] = new[name].drop_vars(["xy"], errors="ignore")
    old.to_netcdf(tmp_path / "result.nc", engine="netcdf4")
    # the checker refuses that layout (so the test above can fail) ...
    assert any("not recognized by UDUNITS" in e for e in errors(cf_report(tmp_path / "result.nc",
                                                                          tmp_path)))
    got = flotilla.load(tmp_path)  # ... and flotilla.load upgrades it
    assert got.attrs["result_format_read"] == 2
    for whole, (two, one) in COMBINED.items():
        np.testing.assert_array_equal(got[two].values, new[two].values)
        np.testing.assert_array_equal(got[one].values, new[one].values)
        assert got[two].attrs["units"] == VARIABLES[two][1]
    assert "pose" not in got.data_vars and "axis" not in got.dims


@pytest.mark.parametrize("name", ["run", "batch", "lean"])
def test_files_written_by_format_2_load_in_the_current_layout(name):
    """tests/data/format2/*.nc were written by flotilla 0.2 before the CF layout (commit
    861f38b: a 1 s paper run saved every 0.5 s, a batch of seeds 0 and 1, and the same batch
    with record=False). flotilla.load gives every one in the current layout: no mixed
    variable, no axis dimension, the split ones with the numbers of the old arrays."""
    import xarray as xr

    from flotilla.dataset import RESULT_FORMAT

    path = ROOT / "tests" / "data" / "format2" / f"{name}.nc"
    with xr.open_dataset(path, decode_times=False) as raw:
        raw = raw.load()
    ds = flotilla.load(path)
    assert ds.attrs["result_format"] == RESULT_FORMAT and ds.attrs["result_format_read"] == 2
    assert "axis" not in ds.dims
    assert not set(COMBINED) & set(ds.data_vars) and "initial_pose" not in ds.data_vars
    np.testing.assert_array_equal(ds.initial_position.values if name != "run" else
                                  ds.position.values,
                                  raw["initial_pose" if name != "run" else "pose"].values[..., :2])
    if name != "lean":
        np.testing.assert_array_equal(ds.heading.values, raw["pose"].values[..., 2])
        np.testing.assert_array_equal(ds.control_moment.values, raw["control"].values[..., 2])
        assert ds.position.attrs["units"] == "m"
