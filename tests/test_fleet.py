"""The large-fleet generator (flotilla.fleet): lattice geometry, scaled obstacles, typed
errors, the TOML it writes, and a short run of a generated fleet."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flotilla
from flotilla.cli import main
from flotilla.errors import ArgumentError
from flotilla.fleet import fleet_obstacles, lattice_offsets, lattice_side

R_S = 5.0


def _pair_min(xy):
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return d.min()


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 17, 100, 301])
@pytest.mark.parametrize("spacing", [10.5, 20.0])
def test_lattice_geometry(n, spacing):
    l = lattice_offsets(n, spacing)
    m = lattice_side(n)
    assert l.shape == (n, 2)
    assert m % 2 == 0 and m * m >= n and (m - 2) ** 2 < n or m == 2
    assert len({tuple(r) for r in l}) == n
    if n > 1:
        assert _pair_min(l) >= spacing * (1 - 1e-12)
    # every coordinate is an odd multiple of spacing/2, so |l_i| >= spacing/sqrt(2) > R_s
    assert np.hypot(*l.T).min() >= spacing / math.sqrt(2) * (1 - 1e-12)
    assert np.hypot(*l.T).min() > R_S
    # (coordinates of a few km divided by spacing/2: exact up to ~1e-13; 1e-9 is a loose bound)
    np.testing.assert_allclose(np.mod(l / (spacing / 2), 2), 1.0, atol=1e-9)
    assert np.all(np.diff(l[:, 0]) <= 0)  # front rank first


def test_lattice_last_rank_fills_from_the_middle():
    l = lattice_offsets(18, 20.0)  # side 6: three full ranks, none partial
    assert np.ptp(l[:, 1]) == 100.0
    l = lattice_offsets(20, 20.0)  # 3 full ranks of 6 and 2 in the middle of the fourth
    np.testing.assert_array_equal(np.sort(l[18:, 1]), [-10.0, 10.0])


def test_fleet_scenario_is_valid_and_scaled():
    n, spacing, jitter = 60, 20.0, 3.0
    sc = flotilla.fleet_scenario(n, spacing, seed=5, jitter=jitter, heading_spread=0.4)
    assert sc.n_agents == n and len(sc.obstacles) == 3
    l = np.array(sc["formation"]["offsets"])
    np.testing.assert_array_equal(l, lattice_offsets(n, spacing))
    pose = np.array(sc["initial"]["pose"])
    assert np.abs(pose[:, :2] - l).max() <= jitter + 1e-6  # reference starts at the origin
    assert np.abs(pose[:, 2]).max() <= 0.4 + 1e-6
    assert _pair_min(pose[:, :2]) >= 2 * R_S
    width = np.ptp(l[:, 1])
    radii = [o[2] for o in sc.obstacles]
    np.testing.assert_allclose(radii, np.array([40.0, 20.0, 10.0]) * width / 120.0)
    front = l[:, 0].max()
    o1, o2, o3 = sc.obstacles
    # the front rank reaches O2's near edge after encounter_time = 60 s at 1 m/s
    assert o2[0] - o2[2] == pytest.approx(front + 60.0)
    assert o2[0] == o3[0] and o1[0] > o2[0] and o1[1] == 0.0 and o2[1] == -o3[1] < 0
    for ox, oy, r in sc.obstacles:
        assert np.hypot(pose[:, 0] - ox, pose[:, 1] - oy).min() > r + 2 * R_S
    # reproducible from its seed; another seed moves the AUVs, not the slots
    again = flotilla.fleet_scenario(n, spacing, seed=5, jitter=jitter, heading_spread=0.4)
    assert again["initial"]["pose"] == sc["initial"]["pose"]
    other = flotilla.fleet_scenario(n, spacing, seed=6, jitter=jitter, heading_spread=0.4)
    assert other["initial"]["pose"] != sc["initial"]["pose"]


def test_fleet_scenario_text_round_trips():
    sc = flotilla.fleet_scenario(7, 15.0, duration=12.5)
    back = flotilla.parse_scenario(sc.text)
    assert back.values == sc.values and back.obstacles == sc.obstacles
    bare = flotilla.fleet_scenario(7, obstacles=False)
    assert bare.obstacles == () and flotilla.parse_scenario(bare.text).obstacles == ()


def test_small_fleets_keep_half_the_paper_obstacles():
    obs = fleet_obstacles(lattice_offsets(2, 20.0), 1.0, 10.0)
    assert [o[2] for o in obs] == [20.0, 10.0, 5.0]


@pytest.mark.parametrize("kwargs, name", [
    ({"n": 0}, "n_agents"), ({"n": 100_001}, "n_agents"), ({"n": 2.5}, "n_agents"),
    ({"n": True}, "n_agents"), ({"n": 4, "spacing": 10.0}, "spacing"),
    ({"n": 4, "spacing": float("nan")}, "spacing"), ({"n": 4, "jitter": 5.0}, "jitter"),
    ({"n": 4, "jitter": -1.0}, "jitter"), ({"n": 4, "heading_spread": 4.0}, "heading_spread"),
    ({"n": 4, "encounter_time": -1.0}, "encounter_time"), ({"n": 4, "seed": -1}, "seed"),
])
def test_fleet_scenario_refuses_bad_arguments(kwargs, name):
    with pytest.raises(ArgumentError) as exc:
        flotilla.fleet_scenario(**kwargs)
    assert str(exc.value).startswith(f"{name} = ")
    assert "\n" not in str(exc.value)


def test_fleet_scenario_values_still_validated():
    with pytest.raises(flotilla.ScenarioError, match="simulation.dt"):
        flotilla.fleet_scenario(4, dt=-0.01)


def test_cli_fleet_writes_a_runnable_scenario(tmp_path, capsys):
    path = tmp_path / "fleet.toml"
    assert main(["fleet", "12", "--spacing", "25", "--duration", "0.3", "--out",
                 str(path)]) == 0
    assert main(["check", str(path)]) == 0
    assert "12 agents, 3 obstacles" in capsys.readouterr().out
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    ds = flotilla.load(out)
    assert ds.sizes["agent"] == 12
    assert main(["fleet", "12", "--spacing", "9", "--out", str(tmp_path / "bad.toml")]) == 2
    assert "spacing = 9.0" in capsys.readouterr().err
