"""The rules that let the compiled core run without Numba's reference counting.

The functions of the core are compiled with ``vmath.jit`` (``_nrt=False``): Numba emits no
reference counting in them, so a step passes its parameter and work tuples (dozens of arrays)
to its stages for free. That is safe only under three rules, checked here:

1. Every non-inlined compiled function of the package states its mode (``_nrt`` set), so
   that no function inherits the mode of whichever caller happened to compile it first.
2. A function without reference counting returns no array (nor a tuple holding one): a
   caller with reference counting would release a reference it was never given. Numba
   refuses only a bare new array; the return types of every compiled signature of these
   functions (those compiled here and those in Numba's cache index) are checked, and a
   static check of the return statements covers functions not compiled yet.
3. Nothing leaks: a function without reference counting that received a new reference from
   a callee would never release it, and the arrays of every chunk would stay allocated. No
   such function calls a counting one that returns arrays (a check of the source), and
   Numba's own allocation counters (``NUMBA_NRT_STATS=1``, in a child process) show that
   repeated runs, with every section of the engine on, in a batch and ended by faults (a
   fault's check, a step that overflows), leave no allocation behind. A release too many
   (rule 2) would not show in these counters: the compiled return types are checked.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import pkgutil
import subprocess
import sys
import textwrap

from numba import types
from numba.core.registry import CPUDispatcher

import flotilla

def _core_modules():
    """Every module of the package (compiled functions may live anywhere in it)."""
    names = ["flotilla"] + [m.name for m in pkgutil.walk_packages(flotilla.__path__, "flotilla.")]
    return [importlib.import_module(n) for n in names]


def _dispatchers():
    seen = {}
    for mod in _core_modules():
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                seen[f"{mod.__name__}.{name}"] = obj
    return seen


def _holds_array(t):
    if isinstance(t, types.Array):
        return True
    if isinstance(t, types.BaseTuple):
        return any(_holds_array(u) for u in t.types)
    return False


def _signatures(d):
    """The argument types of every compiled version of d: those of this process and those
    in its on-disk cache index (Numba's ``_CacheImpl`` index keys: (signature, ...))."""
    sigs = set(d.overloads)
    cache = getattr(d, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_load_index", None)
    if index is not None:
        sigs |= {key[0] for key in index()}
    return sigs


def _inlined(d):
    return d.targetoptions.get("inline", "never") == "always"


def test_the_core_has_compiled_functions():
    d = _dispatchers()
    assert len(d) > 100
    assert "flotilla.engine.step.advance" in d


def test_every_called_function_states_its_mode():
    unstated = [n for n, d in _dispatchers().items()
                if not _inlined(d) and "_nrt" not in d.targetoptions]
    assert unstated == []


def test_the_step_runs_without_reference_counting():
    d = _dispatchers()
    for name in ["engine.step.advance", "engine.step.evaluate", "engine.step.safety_stage",
                 "engine.step.thrusters", "engine.monitors.check",
                 "learning.composite.network_output", "learning.composite.weight_update"]:
        assert d[f"flotilla.{name}"].targetoptions["_nrt"] is False, name
    for name in ["engine.loop.run_chunk", "engine.step.new_work", "engine.layout.new_record"]:
        assert d[f"flotilla.{name}"].targetoptions["_nrt"] is True, name


def test_only_the_loops_chunk_releases_the_gil_and_runs_in_threads_in_parallel(tmp_path):
    """run_chunk is the one function Python calls for long: it releases the GIL (and the
    batch's wrapper, which threads call). Two streamed runs in two threads give what they give
    alone (their result.nc files are written one at a time: files.HDF5_LOCK)."""
    import threading

    import flotilla
    from killing import differences

    d = _dispatchers()
    released = sorted(n for n, f in d.items() if f.targetoptions.get("nogil"))
    assert released == ["flotilla.batch.run_batch_chunk", "flotilla.engine.loop.run_chunk"]
    s = flotilla.load_scenario("paper").with_value("simulation.duration", 3.0)
    methods = ("CNL-FC", "NNL")
    for m in methods:
        flotilla.simulate(s, method=m, out=tmp_path / "alone" / m)
    errors = []

    def run(m):
        try:
            flotilla.simulate(s, method=m, out=tmp_path / "threads" / m, chunk_steps=50)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(m,)) for m in methods]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for m in methods:
        assert differences(tmp_path / "alone" / m, tmp_path / "threads" / m) == []


def _returned_names(fn):
    """Names a function's return statements can hand back as they are: a bare name, the
    branches of ``a if c else b`` and the items of a returned tuple."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    names = set()

    def collect(v):
        if isinstance(v, ast.Name):
            names.add(v.id)
        elif isinstance(v, ast.IfExp):
            collect(v.body)
            collect(v.orelse)
        elif isinstance(v, ast.Tuple):
            for e in v.elts:
                collect(e)

    for node in ast.walk(tree):
        if isinstance(node, ast.Return) and node.value is not None:
            collect(node.value)
    return names


def test_no_function_without_reference_counting_has_an_array_in_its_return_type(short_paper):
    flotilla.simulate(short_paper.with_value("simulation.duration", 0.5)
                      .with_value("safety.filter", "barrier")
                      .with_value("actuator.max_force", [3000.0, 2500.0, 1500.0])
                      .with_value("actuator.anti_windup", "auxiliary")
                      .with_value("sensors.pose_std", [0.1, 0.1, 0.01]))
    checked, wrong = 0, []
    for name, d in _dispatchers().items():
        if _inlined(d) or d.targetoptions.get("_nrt", True):
            continue
        for sig in _signatures(d):
            if sig not in d.overloads:
                d.compile(sig)  # from the cache: its return type
            cres = d.overloads[sig]
            checked += 1
            if _holds_array(cres.signature.return_type):
                wrong.append((name, str(cres.signature.return_type)))
    assert checked > 80
    assert wrong == []


#: Arguments returned as they are that are scalars (float64 or int64), not arrays: reviewed.
SCALARS_PASSED_ON = {
    "flotilla.control.safety.pair_constraint": {"dx", "dy"},
    "flotilla.control.safety.obstacle_constraint": {"dx", "dy"},
    "flotilla.control.safety._fallback": {"anx", "any_"},
    "flotilla.control.safety._solve": {"anx", "any_"},
    "flotilla.control.safety._solve_active": {"anx", "any_"},
    "flotilla.formation.cells._keep_pair": {"m"},
    "flotilla.engine.loop.chunk_loop": {"n_steps"},
}


def test_no_function_without_reference_counting_returns_an_argument():
    """Numba refuses to compile a function without reference counting that returns an
    array it made (a view, a tuple field); the one form it accepts is returning an argument
    array, which a caller with reference counting would later release once too often. So
    no such function returns an argument as it is, except the scalars listed (reviewed)."""
    checked, wrong = 0, []
    for name, d in _dispatchers().items():
        if _inlined(d) or d.targetoptions.get("_nrt", True):
            continue
        checked += 1
        args = set(inspect.signature(d.py_func).parameters)
        returned = (_returned_names(d.py_func) & args) - SCALARS_PASSED_ON.get(name, set())
        if returned:
            wrong.append((name, sorted(returned)))
    assert checked > 100
    assert wrong == []


#: Functions with reference counting that return no array, so that a function without it may
#: call them (their own allocations are released inside them).
NO_ARRAY_RETURNED = {"flotilla.engine.monitors.first_nonfinite_agent"}


def _called_names(fn):
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            names.add(f.id if isinstance(f, ast.Name) else getattr(f, "attr", None))
    return names


def test_no_function_without_reference_counting_calls_one_that_returns_a_new_array():
    """A function without reference counting would never release the reference a counting
    callee hands back with a new array (a leak of the array, every call). Checked on the
    source: the counting functions it may call are the ones that return no array; the
    inlined functions count too, as they may be inlined into a function without it."""
    d = _dispatchers()
    counting = {name.rsplit(".", 1)[1]: name for name, f in d.items()
                if not _inlined(f) and f.targetoptions.get("_nrt") is True
                and name not in NO_ARRAY_RETURNED}
    wrong = []
    for name, f in d.items():
        if not _inlined(f) and f.targetoptions.get("_nrt", True):
            continue  # a counting function may call anything
        if name in ("flotilla.engine.loop.diagnose",):
            continue  # inlined into run_chunk only (it allocates: Numba refuses it elsewhere)
        bad = _called_names(f.py_func) & set(counting)
        if bad:
            wrong.append((name, sorted(bad)))
    assert len(counting) >= 8
    assert wrong == []


_LEAK_SCRIPT = """
import gc, json, flotilla
from numba.core.runtime import rtsys
import copy
from flotilla.faults import NonFinite, ThrustSpike
from flotilla.scenario import from_dict
s = flotilla.load_scenario("paper").with_value("simulation.duration", 3.0)
d = copy.deepcopy(s.given)  # every section of the engine on
d["obstacle"] = [{"center": [280.0, 190.0], "radius": 10.0},
                 {"center": [280.0, 110.0], "radius": 10.0, "velocity": [0.0, 0.5]}]
d["formation"] = {"change": [{"time": 1.0, "blend_time": 1.0, "offsets": s.given.get(
    "formation", {}).get("offsets") or s.values["formation"]["offsets"]}]}
every = (from_dict(d, name="every")
         .with_value("safety.filter", "barrier").with_value("safety.prediction", "spem")
         .with_value("actuator.max_force", [3000.0, 2500.0, 1500.0])
         .with_value("actuator.time_constant", 0.1).with_value("actuator.anti_windup", "auxiliary")
         .with_value("current.speed", 0.3).with_value("current.speed_std", 0.1)
         .with_value("sensors.pose_std", [0.1, 0.1, 0.01])
         .with_value("sensors.bias_std", [0.05, 0.05, 0.01, 0.01, 0.01, 0.001]))
counts = []
for _ in range(3):
    r = flotilla.simulate(s, chunk_steps=100)
    e = flotilla.simulate(every, chunk_steps=100)
    b = flotilla.simulate_batch(s, seeds=[1, 2], chunk_steps=100, threads=1)
    f1 = flotilla.simulate(s, faults=[NonFinite(1.0, 2)], chunk_steps=100)  # a fault's check
    f2 = flotilla.simulate(s, faults=[ThrustSpike(1.0, 2, (1e200, 0.0, 0.0))],
                           chunk_steps=100)  # a step that overflows: the sub-step diagnosis
    assert f1.status == f2.status == "failed", (f1.failure, f2.failure)
    del r, e, b, f1, f2
    gc.collect()
    a = rtsys.get_allocation_stats()
    counts.append([a.alloc - a.free, a.mi_alloc - a.mi_free, a.alloc])
print(json.dumps(counts))
"""


def test_repeated_runs_leave_no_allocation_behind():
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", _LEAK_SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    counts = json.loads(out.stdout.strip().splitlines()[-1])
    (live1, mi1, total1), (live2, mi2, total2), (live3, mi3, total3) = counts
    assert total3 > total2 > total1  # the runs did allocate (the counters are on)
    assert live3 == live2 and mi3 == mi2, counts  # and the second and third left nothing


def test_every_scenario_types_the_engine_entry_alike(paper):
    """One compiled signature of the engine for every scenario: Numba types a read-only array
    apart from a writable one, so a single read-only parameter (a broadcast view: one agent,
    a radius given per agent) would compile the whole engine again (a minute). The types of
    run_chunk's parameter argument are compared, with nothing compiled."""
    from numba import typeof

    from flotilla.engine.layout import prepare

    one = flotilla.parse_scenario(
        '[formation]\noffsets = [[30.0, 0.0]]\n[initial]\npose = [[200.0, 140.0, 0.0]]\n')
    two = paper.with_value("vehicle.radius", [0.5 + 0.1 * i for i in range(paper.n_agents)])
    kinds = {}
    for name, sc in [("paper", paper), ("one agent", one), ("radius per agent", two)]:
        ep = prepare(sc.params()[0])
        arrays = [v for f in ep for v in (f if isinstance(f, tuple) else (f,))
                  if hasattr(v, "flags")]  # the path table's arrays too
        assert len(arrays) > 30 and all(v.flags.writeable and v.flags.c_contiguous
                                        for v in arrays), name
        kinds[name] = typeof(ep)
    assert len(set(kinds.values())) == 1, kinds


def test_child_processes_of_the_tests_import_the_same_flotilla():
    """A test's child process that imported another copy of flotilla (the source tree while
    the tests run the installed package, as in CI) would compile the whole engine again into
    that copy's cache (a minute or more). An environment that sets PYTHONPATH comes from
    tests/killing.py's child_env, which points at the copy this process imported; no test
    names the source tree itself (a child given no environment inherits this process's,
    which imports the same copy)."""
    import re
    from pathlib import Path

    here = Path(__file__).resolve().parent
    offenders = [f"{p.name}:{i}" for p in sorted(here.glob("*.py")) if p.name != "killing.py"
                 for i, line in enumerate(p.read_text().splitlines(), 1)
                 if re.search(r"PYTHONPATH[\"']?\]?\s*[=:]\s*(str\(|SRC|os\.|ROOT|[\"'])"
                              r"|[\"']src[\"']\)|/ [\"']src[\"']", line)
                 and "test_child_processes" not in line]
    assert offenders == [], offenders
