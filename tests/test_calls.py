"""Calls through an address (flotilla.engine.calls): the engine's loop calls its step that way
so that the step is not compiled again inside the loop's module."""

import numpy as np
import pytest
from numba import njit, types

import flotilla
import pickle

from flotilla.engine.calls import Address, address_of, call_at, signature_key
from flotilla.engine.layout import prepare
from flotilla.engine.loop import Kernels, advance_at, evaluate_at, initial_state, kernels_for
from flotilla.engine.layout import unpack
from flotilla.engine.step import block_end, fleet_end, new_work, vehicle_stage
from test_safety_engine import HEAD_ON

_VEC = types.Array(types.float64, 1, "C")


@njit(no_cpython_wrapper=True)
def _callee(x, out, scale):
    """A callee with an array result written in place and a tuple-free scalar return."""
    s = 0.0
    for i in range(x.size):
        out[i] = np.exp(x[i]) * scale[0] + scale[1]
        s += out[i]
    return s


@njit
def _through_address(address, key, x, out, scale):
    return call_at(_callee, address, key, (x, out, scale))


@njit
def _direct(x, out, scale):
    return _callee(x, out, scale)


_SCALE = types.UniTuple(types.float64, 2)


def test_a_call_through_an_address_equals_the_direct_call_and_links_nothing():
    x = np.linspace(-1.0, 2.0, 7)
    a, b = np.empty_like(x), np.empty_like(x)
    address, key = address_of(_callee, (_VEC, _VEC, _SCALE))
    got = _through_address(address, key, x, a, (2.0, 0.5))
    want = _direct(x, b, (2.0, 0.5))
    assert got == want and a.tobytes() == b.tobytes()
    callee = _callee.overloads[(_VEC, _VEC, _SCALE)].fndesc.llvm_func_name
    caller = next(iter(_through_address.overloads.values())).library.get_llvm_str()
    direct = next(iter(_direct.overloads.values())).library.get_llvm_str()
    assert "define linkonce_odr" in direct and callee in direct  # linked: compiled again
    assert callee not in caller  # through the address: not even declared by name


def test_a_key_for_other_types_is_refused_in_compiled_code():
    x = np.linspace(-1.0, 2.0, 7)
    address, key = address_of(_callee, (_VEC, _VEC, _SCALE))
    with pytest.raises(RuntimeError, match="not that of its overload"):
        _through_address(address, key + 1, x, np.empty_like(x), (2.0, 0.5))
    name = f"{__name__}._callee"
    assert key == signature_key(name, (_VEC, _VEC, _SCALE), types.float64)
    others = [(name, (_VEC, _VEC, types.UniTuple(types.float32, 2)), types.float64),
              (name, (_VEC, _VEC, _SCALE), types.none),  # the callee compiled otherwise
              (name + "2", (_VEC, _VEC, _SCALE), types.float64)]
    assert all(signature_key(*o) != key for o in others)


def test_named_tuples_are_keyed_with_their_field_names():
    """Two fields of the same type swapped read the same in a Numba type's repr."""
    from collections import namedtuple

    from numba import typeof

    a = typeof(namedtuple("Pair", "left right")(np.zeros(2), np.zeros(2)))
    b = typeof(namedtuple("Pair", "right left")(np.zeros(2), np.zeros(2)))
    assert repr(a) == repr(b)
    assert signature_key("f", (a,), types.none) != signature_key("f", (b,), types.none)


def test_addresses_refuse_to_be_pickled():
    address = address_of(_callee, (_VEC, _VEC, _SCALE))
    assert isinstance(address, Address)
    for value in (address, Kernels(address, address, address, np.zeros(8, np.int64))):
        with pytest.raises(TypeError, match="only in the process"):
            pickle.dumps(value)


def _one_step(k, x, ep):
    """evaluate_at then advance_at from (0, x) with the kernels k: the new state is finite.
    Returns the work buffers."""
    ws = new_work(ep, 0.01)
    evaluate_at(k, 0.0, x, ep, ws)
    x1 = np.full_like(x, np.nan)
    advance_at(k, 0.0, x, x1, 0.01, 0.01, ws.wc, ep, ws)
    assert np.isfinite(x1).all()
    return ws


def test_the_engine_step_through_its_kernels_is_the_one_the_loop_runs(short_paper):
    """advance_at / evaluate_at (what tests and tools call) with the kernels of ep; a wrong
    key stops the step before it runs; kernels are looked up once per type of ep."""
    p, _ = short_paper.params()
    ep = prepare(p)
    k = kernels_for(ep)
    assert kernels_for(prepare(p)) is k  # same type of EngineParams: the same lookup
    one = prepare(flotilla.parse_scenario(
        '[formation]\noffsets = [[30.0, 0.0]]\n[initial]\npose = [[200.0, 140.0, 0.0]]\n')
        .params()[0])
    assert kernels_for(one) is k  # one agent types alike (engine.layout.writable)
    x = initial_state(p, **short_paper.initial())
    ws = _one_step(k, x, ep)
    x2 = np.full_like(x, np.nan)
    with pytest.raises(RuntimeError, match="advance"):
        advance_at(k._replace(advance=Address(k.advance.address, k.advance.key ^ 1)), 0.0, x,
                   x2, 0.01, 0.01, ws.wc, ep, ws)
    assert np.isnan(x2).all()


def test_the_loop_through_its_address_is_shared_and_checked(short_paper):
    """run_chunk calls chunk_loop through kernels.loop: a single run and a batch's wrapper
    (the Watch and Monitor types of batch.member_types) share one compiled loop, and a wrong
    key stops the chunk before it runs."""
    from flotilla.batch import member_types, stack_watch
    from flotilla.engine.layout import Monitor, new_monitor
    from flotilla.engine.loop import kernels_of, run_chunk

    p, w = short_paper.params()
    ep = prepare(p)
    mon = new_monitor(p.offsets.shape[0], p.obstacles.shape[0])
    k = kernels_for(ep, w, mon)
    M = Monitor(*[np.stack([f]) for f in mon])
    assert kernels_of(ep, *member_types(stack_watch([w]), M)) is k
    x = initial_state(p, **short_paper.initial())
    done = run_chunk(x, 0, 3, 0.01, 1, ep, w, mon, k)
    assert done[1] == 3 and np.isfinite(done[0]).all()
    bad = k._replace(loop=Address(k.loop.address, k.loop.key ^ 1))
    with pytest.raises(RuntimeError, match="chunk_loop"):
        run_chunk(x, 0, 3, 0.01, 1, ep, w, mon, bad)


#: Two AUVs head-on (tests/test_safety_engine.py) for 2 s, with the safety filter.
_FILTERED = (HEAD_ON.replace("duration = 30.0", "duration = 2.0")
             + '\n[safety]\nfilter = "barrier"\n')


def test_optional_stages_are_called_through_their_addresses_only_when_used(short_paper):
    """The step calls its optional stages (engine.step.OPTIONAL) through the addresses in
    ws.calls (kernels.optional): a run without them has zeros there, which it never calls;
    the filter's scenario has the safety filter's address (and only that one), looked up once
    per type of EngineParams; the run goes on; a wrong key stops the step before it runs."""
    from flotilla.engine.layout import new_monitor
    from flotilla.engine.loop import run_chunk
    from flotilla.engine.step import OPTIONAL, SAFETY, optional_calls, rhs

    p0, _ = short_paper.params()
    assert not kernels_for(prepare(p0)).optional.any()
    sc = flotilla.parse_scenario(_FILTERED, name="filtered")
    p, w = sc.params()
    ep = prepare(p)
    k = kernels_for(ep)
    on = [i for i in range(len(OPTIONAL)) if k.optional[2 * i] != 0]
    assert [OPTIONAL[i] for i in on] == ["safety_stage"]
    assert (k.optional == optional_calls(ep)).all() and not k.optional.flags.writeable
    assert kernels_for(prepare(p)) is k
    x = initial_state(p, **sc.initial())
    ws = new_work(ep, 0.01)
    evaluate_at(k, 0.0, x, ep, ws)
    assert (ws.calls == k.optional).all()
    x_dot, out = rhs(0.0, x, ep)
    assert np.isfinite(x_dot).all() and np.isfinite(out.control).all()
    x_ro = x.copy()
    x_ro.flags.writeable = False
    again = rhs(0, x_ro, ep)  # an int time and a read-only state: the same types inside
    assert (again[0] == x_dot).all()
    mon = new_monitor(2, 0)
    done = run_chunk(x, 0, 50, 0.01, 1, ep, w, mon, kernels_for(ep, w, mon))
    assert done[1] == 50 and np.isfinite(done[0]).all()
    wrong = k.optional.copy()
    wrong[SAFETY + 1] ^= 1
    wrong.flags.writeable = False
    bad = kernels_for(ep, w, mon)._replace(optional=wrong)
    with pytest.raises(RuntimeError, match="safety_stage"):
        run_chunk(x, 0, 50, 0.01, 1, ep, w, new_monitor(2, 0), bad)
    with pytest.raises(RuntimeError, match="safety_stage"):
        evaluate_at(bad, 0.0, x, ep, new_work(ep, 0.01))


@pytest.mark.parametrize("case, stages", [
    ("SMALL_FLEET_LAG", ["thrusters"]),  # a lag and anti-windup in a steady current
    ("SMALL_FLEET_SENSORS", ["thrusters", "held_inputs"]),  # limits and white noise
    ("SMALL_FLEET_DRIFT", ["thrusters", "held_inputs", "step_discrete"]),  # bias, variation
    ("SMALL_FLEET_MOVING", []), ("SMALL_FLEET_CIRCLE", [])])  # their stages stay linked
def test_each_optional_stage_a_scenario_runs_is_looked_up(case, stages):
    """Each feature's scenario (tests/test_twin_compare.py) has the addresses of the optional
    stages it runs, and only those, and runs a step through them."""
    import test_twin_compare as cases
    from flotilla.engine.step import OPTIONAL

    sc = flotilla.parse_scenario(getattr(cases, case), name=case.lower())
    p, w = sc.params()
    ep = prepare(p)
    k = kernels_for(ep, w)
    assert [name for i, name in enumerate(OPTIONAL) if k.optional[2 * i] != 0] == stages
    _one_step(k, initial_state(p, **sc.initial()), ep)


@njit(error_model="numpy", _nrt=False)
def _stage_and_step_end(t, x, x_new, ep, ws):
    """Not cached: its module holds the inlined code of vehicle_stage and of the step's end
    (block_end, fleet_end)."""
    from_x = unpack(x, ep.slot_offset.shape[1], ep.centres.shape[0])
    to_x = unpack(x_new, ep.slot_offset.shape[1], ep.centres.shape[0])
    vehicle_stage(np.int64(1), t, 10.0, -0.7, ws.ys, from_x.weights, ws.wc, ep, ws)
    block_end(0.01, ws.wc, from_x, to_x, ep, ws)
    fleet_end(t, t + 0.01, from_x, to_x, ep, ws)


def test_the_optional_stages_are_not_linked_into_the_step(short_paper):
    """The code that calls the optional stages (vehicle_stage, block_end and fleet_end,
    inlined into a harness compiled here) holds no reference to them, not even a
    declaration: their code is neither compiled for nor linked into a run that does not use
    them."""
    from flotilla.engine.step import OPTIONAL

    p, _ = short_paper.params()
    ep = prepare(p)
    x = initial_state(p, **short_paper.initial())
    ws = new_work(ep, 0.01)
    evaluate_at(kernels_for(ep), 0.0, x, ep, ws)
    _stage_and_step_end(0.0, x, x.copy(), ep, ws)
    ir = next(iter(_stage_and_step_end.overloads.values())).library.get_llvm_str()
    def symbol(name):  # how Numba's mangled symbols spell a function's name
        return f"{len(name)}{name}"

    assert symbol("control_law") in ir  # a linked callee: its symbol is declared
    for name in OPTIONAL:  # (the name itself is in the key check's error message)
        assert symbol(name) not in ir, name
