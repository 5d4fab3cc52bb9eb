"""CPU time of one 500 s paper run in process (the least of three, after a warm-up), to
compare commits like for like: ``PYTHONPATH=<worktree>/src python tools/paper_cpu_time.py``."""
import time, flotilla
s = flotilla.load_scenario("paper")
flotilla.simulate(s.with_value("simulation.duration", 5.0))
ts=[]
for _ in range(3):
    t0=time.process_time(); flotilla.simulate(s); ts.append(time.process_time()-t0)
print(min(ts), ts)
