"""Figures of the paper (2-13) and the fleet animation, from saved or in-memory results.

Never called from inside the simulation. Needs matplotlib (``pip install 'flotilla[plot]'``);
without it every function raises :class:`~flotilla.errors.MissingDependencyError`.

    import flotilla
    from flotilla import plotting
    runs = {m: flotilla.load(f"results/{m}") for m in flotilla.METHODS}
    fig = plotting.fig06_error_funnel(runs, agent=1)
    fig.savefig("fig06.pdf")
    plotting.save_figures(runs, "results/figures")     # fig02 ... fig13, png + pdf
"""

from __future__ import annotations

from pathlib import Path

from ._common import METHOD_COLOURS, as_runs, run_metrics
from .figures import (CAPTIONS, FIGURES, USES_METRICS, fig02_trajectories, fig03_obstacle_distances,
                      fig04_inter_agent_distances, fig05_tracking, fig06_error_funnel,
                      fig07_tracking_index, fig08_velocity, fig09_control, fig10_f_estimate,
                      fig11_learning_index, fig12_prediction_error, fig13_weight_norm)


def save_figures(results, out_dir, agent: int = 1, formats=("png", "pdf"),
                 numbers=None, workers: int = 1, metrics=None) -> list[Path]:
    """Write ``figNN.<format>`` for each figure number (default 2-13) into ``out_dir``.

    Returns the paths written, in order (fig. 4 is skipped for a single agent). ``workers``
    > 1 draws the figures in that many forked processes (matplotlib is not thread-safe);
    the files are the same as drawn in one process. ``metrics`` (method -> metrics dict)
    gives the every-step minima and final values written on figs. 3, 4, 7 and 11; by default
    they are taken from the :class:`~flotilla.results.Result` objects given or from the
    ``metrics.json`` beside each loaded ``result.nc``
    (:func:`~flotilla.plotting._common.run_metrics`).
    """
    runs = as_runs(results)
    metrics = run_metrics(results, runs, metrics)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_agents = max(ds.sizes["agent"] for ds in runs.values())
    todo = [num for num in (FIGURES if numbers is None else numbers)
            if not (num == 4 and n_agents < 2)]  # fig. 4 needs pairs
    jobs = [(num, agent, tuple(formats), out, metrics) for num in todo]
    if workers > 1 and len(jobs) > 1:
        import multiprocessing

        global _FORKED_RUNS
        _FORKED_RUNS = runs  # inherited by the forked workers, not pickled
        try:
            ctx = multiprocessing.get_context("fork")
            # Slowest figures first (fig. 4, the pair distances) so the workers end together.
            order = sorted(range(len(jobs)), key=lambda k: jobs[k][0] != 4)
            with ctx.Pool(min(workers, len(jobs))) as pool:
                drawn = pool.map(_draw_forked, [jobs[k] for k in order], chunksize=1)
        finally:
            _FORKED_RUNS = None
        by_job = dict(zip(order, drawn))
        return [path for k in range(len(jobs)) for path in by_job[k]]
    return [path for job in jobs for path in _draw(runs, *job)]


_FORKED_RUNS = None


def _draw_forked(job):
    return _draw(_FORKED_RUNS, *job)


def _draw(runs, num, agent, formats, out, metrics) -> list[Path]:
    """Draw figure ``num`` once and save it in each format."""
    extra = {"metrics": metrics} if num in USES_METRICS else {}
    fig = FIGURES[num](runs, agent=agent, **extra)
    written = []
    for k, fmt in enumerate(formats):
        path = out / f"fig{num:02d}.{fmt}"
        fig.savefig(path, format=fmt)
        if k == 0:  # the layout is solved by the first draw; the others reuse it
            fig.set_layout_engine("none")
        written.append(path)
    return written


def __getattr__(name):  # the animation module imports matplotlib.animation: load it on use
    if name == "animate":
        from .animation import animate
        return animate
    raise AttributeError(name)


__all__ = ["CAPTIONS", "FIGURES", "METHOD_COLOURS", "animate", "save_figures",
           "fig02_trajectories", "fig03_obstacle_distances", "fig04_inter_agent_distances",
           "fig05_tracking", "fig06_error_funnel", "fig07_tracking_index", "fig08_velocity",
           "fig09_control", "fig10_f_estimate", "fig11_learning_index",
           "fig12_prediction_error", "fig13_weight_norm"]
