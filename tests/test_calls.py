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
from flotilla.engine.step import new_work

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
    for value in (address, Kernels(address, address, address)):
        with pytest.raises(TypeError, match="only in the process"):
            pickle.dumps(value)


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
    ws = new_work(ep, 0.01)
    evaluate_at(k, 0.0, x, ep, ws)
    x1 = np.full_like(x, np.nan)
    advance_at(k, 0.0, x, x1, 0.01, 0.01, ws.wc, ep, ws)
    assert np.isfinite(x1).all()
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
