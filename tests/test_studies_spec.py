"""Study and tune files: what a good file means, and the bad-file corpus.

Each file in ``tests/data/studies/bad/`` (study files) and ``bad_tune/`` (tune files) holds
one mistake and, on its first line, the message expected (``# expect: KEY = VALUE: ALLOWED``,
the file's name left out). ``flotilla sweep`` / ``flotilla tune`` exit with code 2 and that
one line, and write nothing.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import flotilla
from flotilla.cli import main
from flotilla.studies import StudyError, load_study, load_tune
from killing import child_env

DATA = Path(__file__).parent / "data" / "studies"
BAD = sorted((DATA / "bad").glob("*.toml"))
BAD_TUNE = sorted((DATA / "bad_tune").glob("*.toml"))


def expected(path: Path) -> str:
    first = path.read_text(encoding="utf-8").split("\n", 1)[0]
    assert first.startswith("# expect: "), path.name
    return first[len("# expect: "):]


def test_the_corpus_is_there():
    assert len(BAD) >= 30 and len(BAD_TUNE) >= 10


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_study_file_is_refused_with_one_line(path, tmp_path, capsys):
    with pytest.raises(StudyError) as exc:
        load_study(path)
    assert str(exc.value) == f"{path}: {expected(path)}"
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr()
    assert err.out == ""
    assert err.err.splitlines() == [f"flotilla: invalid study: {path}: {expected(path)}"]
    assert not out.exists()  # nothing run, nothing written


@pytest.mark.parametrize("path", BAD_TUNE, ids=[p.stem for p in BAD_TUNE])
def test_bad_tune_file_is_refused_with_one_line(path, tmp_path, capsys):
    with pytest.raises(StudyError) as exc:
        load_tune(path)
    assert str(exc.value) == f"{path}: {expected(path)}"
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"flotilla: invalid study: {path}: {expected(path)}"]
    assert not out.exists()


def test_missing_study_file(tmp_path, capsys):
    path = tmp_path / "nope.toml"
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"flotilla: invalid study: {path}: <file> = '{path}': an existing study (TOML) file")


def test_grid_points_in_c_order():
    study = load_study(DATA / "grid.toml")
    assert study.dims == [("funnel.floor", [1.0, 0.05]), ("controller.k1", [2.0, 5.0, 10.0])]
    assert study.n_points == 6 and study.runs_per_point == 4
    assert study.overrides(0) == {"funnel.floor": 1.0, "controller.k1": 2.0}
    assert study.overrides(4) == {"funnel.floor": 0.05, "controller.k1": 5.0}
    s4 = study.scenarios[4]
    assert s4["funnel"]["floor"] == 0.05 and s4["controller"]["k1"] == 5.0
    assert s4["simulation"]["duration"] == 1.5 and s4["funnel"]["decay"] == 4.0  # [set]
    assert study.methods == ("CNL-FC", "NNL") and study.seeds == (0, 1)


def test_sampled_points_are_seeded_and_inside_their_ranges():
    a, b = load_study(DATA / "sample.toml"), load_study(DATA / "sample.toml")
    assert a.samples == b.samples and len(a.samples) == 5
    assert a.dims == [("point", [0, 1, 2, 3, 4])]
    k1 = np.array([r[0] for r in a.samples])
    c2 = np.array([r[1] for r in a.samples])
    assert np.all((k1 >= 1.0) & (k1 < 20.0)) and np.all((c2 >= 0.3) & (c2 < 0.8))
    u = np.random.default_rng(11).random((5, 2))  # the documented draw
    assert np.allclose(k1, np.exp(np.log(20.0) * u[:, 0]), rtol=1e-15)
    assert np.allclose(c2, 0.3 + 0.5 * u[:, 1], rtol=1e-15)


def test_fingerprint_follows_what_results_depend_on(tmp_path):
    text = (DATA / "grid.toml").read_text()
    a = tmp_path / "a.toml"
    a.write_text("chunk = 3\n" + text.replace('description = "test grid"',
                                               'description = "other"'))
    b = tmp_path / "b.toml"
    b.write_text(text.replace('seeds = "0:2"', 'seeds = [0, 2]'))
    base = load_study(DATA / "grid.toml").fingerprint()
    assert load_study(a).fingerprint() == base  # description and chunk change nothing
    assert load_study(b).fingerprint() != base


def test_scenario_path_is_relative_to_the_study_file(tmp_path):
    (tmp_path / "sub").mkdir()
    scenario = flotilla.load_scenario("paper").with_value("simulation.duration", 3.0)
    (tmp_path / "sub" / "mine.toml").write_text(scenario.to_toml())
    (tmp_path / "sub" / "s.toml").write_text('scenario = "mine.toml"\n[vary]\n'
                                             '"planner.c2" = [0.4, 0.6]\n')
    study = load_study(tmp_path / "sub" / "s.toml")
    assert study.base["simulation"]["duration"] == 3.0
    assert study.methods == (scenario.method,) and study.seeds == (0,)


def test_tune_file_search_space():
    tune = load_tune(DATA / "tune.toml")
    assert tune.gains == {"controller.k1": (0.5, 50.0), "controller.kc1": (0.0, 2.0)}
    assert tune.is_log("controller.k1") and not tune.is_log("controller.kc1")
    u = tune.to_unit(tune.start)
    assert u == pytest.approx([np.log(5.0 / 0.5) / np.log(100.0), 0.25], rel=1e-15)
    back = tune.from_unit(u)
    assert back["controller.k1"] == pytest.approx(5.0, rel=1e-14)
    assert back["controller.kc1"] == pytest.approx(0.5, rel=1e-14)
    assert tune.from_unit([2.0, -1.0]) == {"controller.k1": 50.0, "controller.kc1": 0.0}
    assert tune.train_seeds == (0, 1) and tune.test_seeds == (10, 11)


def test_import_flotilla_imports_no_study_dependency():
    """``import flotilla`` (and flotilla.studies) pulls in neither dask nor cmaes nor xarray."""
    import subprocess

    code = ("import sys, flotilla, flotilla.studies; print(json.dumps(sorted(m for m in "
            "sys.modules if m.split('.')[0] in ('dask', 'distributed', 'cmaes', 'xarray'))))")
    out = subprocess.run([sys.executable, "-c", "import json; " + code], capture_output=True,
                         text=True, check=True, env=child_env())
    assert json.loads(out.stdout) == []
