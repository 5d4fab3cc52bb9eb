"""The vehicles' stages block by block of agents (engine.step.Blocks): the block size the
engine picks, and runs whose blocks differ giving the same numbers bit for bit.

The vehicles of different agents interact only through their VSPs, which the step computes
for the whole fleet first; so an agent's numbers cannot depend on which block it is in, and
a last block that overlaps the one before it computes that block's agents again, the same.
The cases below force blocks of one and two agents on the twin tests' three-AUV fleets
(blocks of two overlap: agents 0-1 and 1-2), with each feature a block allows (a current,
thruster limits, a lag, anti-windup, moving obstacles, curved paths, formation changes,
a mass per agent), and compare every variable of the result and every metric with the run
in one block.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import flotilla
from flotilla.engine import layout
from flotilla.engine.layout import BLOCK_BYTES, agent_block, prepare
from flotilla.engine.step import block_arrays, new_blocks

import test_twin_compare as T

BLOCKABLE = ["SMALL_FLEET", "SMALL_FLEET_PRINTED", "SMALL_FLEET_OCEAN", "SMALL_FLEET_LAG",
             "SMALL_FLEET_MOVING", "SMALL_FLEET_CIRCLE", "SMALL_FLEET_MOWER",
             "SMALL_FLEET_HETERO"]
WHOLE_FLEET = ["SMALL_FLEET_SENSORS", "SMALL_FLEET_DRIFT", "SMALL_FLEET_SAFE"]


def _numbers(result) -> dict:
    """Every numeric variable of the result's dataset and its metrics without times."""
    out = {}
    ds = result.dataset
    for name in ds.data_vars:
        a = ds[name].values
        if np.issubdtype(a.dtype, np.number) or a.dtype == bool:
            out[name] = a
    metrics = {k: v for k, v in result.metrics.items()
               if k not in ("wall_time_s", "compile_time_s")}
    out["metrics"] = json.dumps(metrics, sort_keys=True, default=str)
    return out


def _run(name, block, monkeypatch, duration=6.0):
    sc = flotilla.parse_scenario(getattr(T, name), name=name.lower())
    sc = sc.with_value("simulation.duration", duration)
    seen = []

    def forced(n, n_rbf, whole_fleet):
        seen.append(whole_fleet)
        return n if (whole_fleet or block is None) else block

    monkeypatch.setattr(layout, "agent_block", forced)
    p, _ = sc.params()
    assert prepare(p).agent_block == (p.offsets.shape[0] if block is None else block)
    # chunks of 150 steps: each chunk's first stage is the fleet's, copied into the blocks
    return _numbers(flotilla.simulate(sc, chunk_steps=150)), seen


def _same(a: dict, b: dict) -> list:
    """The keys whose values differ in any byte."""
    assert a.keys() == b.keys()
    return [k for k in a if not (np.shape(a[k]) == np.shape(b[k])
                                 and np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes())]


@pytest.mark.parametrize("name", BLOCKABLE)
def test_blocks_of_one_and_two_agents_give_the_run_of_one_block(name, monkeypatch):
    whole, seen = _run(name, None, monkeypatch)
    assert seen and not any(seen)
    for block in (1, 2):
        blocked, _ = _run(name, block, monkeypatch)
        assert _same(whole, blocked) == [], (name, block)


@pytest.mark.parametrize("name", WHOLE_FLEET)
def test_the_filter_sensors_and_a_varying_current_take_the_whole_fleet(name, monkeypatch):
    sc = flotilla.parse_scenario(getattr(T, name), name=name.lower())
    p, _ = sc.params()
    seen = []
    monkeypatch.setattr(layout, "agent_block", lambda n, n_rbf, whole: seen.append(whole) or 1)
    assert prepare(p).agent_block == 1 and seen == [True]  # the flag the size is chosen with
    monkeypatch.undo()
    assert agent_block(p.offsets.shape[0], 10 ** 6, True) == p.offsets.shape[0]
    with pytest.raises(ValueError, match="agents per block"):
        prepare(p, block=1)


def test_the_block_size_keeps_a_block_within_the_budget_in_equal_blocks():
    per_agent = 8 * (10 * 147 + 150)
    largest = BLOCK_BYTES // per_agent
    for n in (1, 10, largest, largest + 1, 300, 999, 1000, 4096):
        b = agent_block(n, 147, False)
        blocks = -(-n // b)
        assert 1 <= b <= n and b * per_agent <= BLOCK_BYTES
        assert blocks == -(-n // largest)  # the fewest blocks within the budget
        assert blocks * b - n < blocks  # of equal size: the overlap: under one agent a block
        assert agent_block(n, 147, True) == n
    assert agent_block(10, 147, False) == 10  # the paper's fleet: one block
    assert agent_block(1000, 147, False) == 143  # seven blocks


def test_blocks_start_where_they_cover_the_fleet_once_the_last_ending_at_n():
    p, _ = flotilla.parse_scenario(T.SMALL_FLEET_HETERO, name="hetero").params()
    for block, starts in ((1, [0, 1, 2]), (2, [0, 1]), (3, [])):  # one block: none stored
        ep = prepare(p, block=block)
        bl = new_blocks(ep)
        assert list(bl.starts) == starts and bl.size == block
        for k, s in enumerate(starts):  # each block's masses are its agents'
            a = block_arrays(bl.buffers[k], ep.axis_u.size, ep.axis_v.size, ep.axis_r.size,
                             ep.centres.shape[0], block)
            assert a.phi.shape == (4, block, ep.centres.shape[0])
            for name in ("mass", "inv_mass", "damp_lin", "damp_quad"):
                assert np.array_equal(getattr(a, name), getattr(ep, name)[:, s:s + block])
    with pytest.raises(ValueError, match="1..3"):
        prepare(p, block=4)


def test_only_a_fleet_in_blocks_looks_up_the_blocked_step():
    from flotilla.engine.step import OPTIONAL, optional_calls

    p, _ = flotilla.parse_scenario(T.SMALL_FLEET, name="small").params()
    for block, stages in ((3, []), (2, ["advance_blocks", "scatter_blocks"])):
        calls = optional_calls(prepare(p, block=block))
        assert [name for i, name in enumerate(OPTIONAL) if calls[2 * i] != 0] == stages


def test_a_fleet_over_the_budget_runs_in_overlapping_blocks_as_in_one(monkeypatch):
    """163 lattice agents with the paper's 147 nodes: two blocks of 82 (agents 0-81 and
    81-162: the last overlaps by one), with the cell list on; the same run in one block."""
    sc = flotilla.fleet_scenario(163, duration=1.0)
    p, _ = sc.params()
    assert prepare(p).agent_block == 82
    blocked = _numbers(flotilla.simulate(sc, chunk_steps=40))
    monkeypatch.setattr(layout, "agent_block", lambda n, n_rbf, whole: n)
    assert _same(_numbers(flotilla.simulate(sc, chunk_steps=40)), blocked) == []


def test_a_batch_of_fleets_in_blocks_gives_each_run_alone():
    import xarray as xr

    sc = flotilla.fleet_scenario(163, duration=0.4)
    runs = [sc, sc.with_method("NNL")]
    batch = flotilla.simulate_batch(runs, threads=2, chunk_steps=15)
    for i, one in enumerate(runs):
        xr.testing.assert_identical(batch.result(i).dataset,
                                    flotilla.simulate(one, chunk_steps=15).dataset)


def test_a_run_in_one_block_neither_compiles_nor_loads_the_blocked_step():
    """In a new process, a short paper run: advance_blocks and scatter_blocks have no
    overload, so the run looked neither up (engine.step.optional_calls). With an empty
    cache this also shows that the step does not link them (a linked callee is compiled
    with its caller); with a warm one, the callee's code would be inside the caller's cached
    object and not show here."""
    import subprocess
    import sys

    code = ("import flotilla\n"
            "from flotilla.engine import step\n"
            "flotilla.simulate(flotilla.load_scenario('paper')"
            ".with_value('simulation.duration', 0.05))\n"
            "print(len(step.advance_blocks.overloads), len(step.scatter_blocks.overloads),"
            " len(step.advance.overloads))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=600)
    assert out.stdout.split() == ["0", "0", "1"]
