"""Where a cold compile of the paper run spends its time: per compiled function of the
package, Numba's pipeline stages (typing, lowering, LLVM) from each overload's metadata, and
the sum.

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=src python tools/compile_profile.py [--top 25]

Run it with an empty cache directory (the line above): a function loaded from the cache has
no compile times. Each function's "total" includes its own LLVM work on everything linked
into it (Numba links every callee's module into its caller and optimises the whole again).
"""

import argparse
import sys
import time
from collections import defaultdict

import numba
from numba.core.registry import CPUDispatcher


def dispatchers():
    """Every compiled function of the loaded flotilla modules: (qualified name, dispatcher)."""
    seen = set()
    for name, mod in list(sys.modules.items()):
        if not name.startswith("flotilla") or mod is None:
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and id(obj) not in seen:
                seen.add(id(obj))
                yield f"{obj.py_func.__module__}.{obj.py_func.__name__}", obj


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    t0, c0 = time.perf_counter(), time.process_time()
    import flotilla

    s = flotilla.load_scenario("paper").with_value("simulation.duration", 0.2)
    flotilla.simulate(s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rows, stages = [], defaultdict(float)
    for name, d in dispatchers():
        for sig, cres in d.overloads.items():
            times = cres.metadata.get("pipeline_times", {}).get("nopython", {}) if \
                cres.metadata else {}
            total = sum(v.init + v.run + v.finalize for v in times.values())
            lowering = sum(v.init + v.run + v.finalize for k, v in times.items()
                           if k.endswith("native_lowering"))
            for k, v in times.items():
                stages[k.split("_", 1)[1] if "_" in k else k] += v.init + v.run + v.finalize
            rows.append((lowering, total, name))
    rows.sort(reverse=True)
    if not any(r[1] for r in rows):
        sys.exit("no compile times: the engine came from Numba's cache; run with an empty "
                 "NUMBA_CACHE_DIR (see the docstring)")
    print(f"paper run of 0.2 s from an empty cache: {wall:.1f} s wall, {cpu:.1f} s CPU; "
          f"{len(rows)} compiled overloads")
    print("  lowering   total  function  (lowering: its own lowering and the LLVM optimisation "
          "of its module with every callee linked in; total: also the compiling of its "
          "callees, which happens while it is typed)")
    for lowering, total, name in rows[:args.top]:
        print(f"  {lowering:7.2f} s {total:7.2f} s  {name}")
    print(f"  {sum(r[0] for r in rows):7.2f} s           all lowering")
    print("by pipeline stage (sum over all overloads; typing counts the callees it compiles "
          "again):")
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1])[:8]:
        print(f"  {v:7.2f} s  {k}")
    print(f"numba {numba.__version__}")


if __name__ == "__main__":
    main()
