"""Animation of a saved run: the AUVs (triangles along their heading) with short trails, their
virtual structure points, the formation outline through the AUVs, the obstacles (to scale,
with the potential's reach R_s dotted) and a time stamp.

``.gif`` is written with matplotlib's Pillow writer (Pillow comes with matplotlib); ``.mp4``
with ffmpeg from the ``imageio-ffmpeg`` package (``pip install 'flotilla[animate]'``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ArgumentError, MissingDependencyError
from . import _common as c

#: AUV triangle: length and half-width as fractions of the view's width.
AUV_LENGTH, AUV_HALF_WIDTH = 0.018, 0.006


def _writer(path: Path, fps: float):
    c.mpl()
    import matplotlib.animation as anim

    suffix = path.suffix.lower()
    if suffix == ".gif":
        return anim.PillowWriter(fps=fps)
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            raise MissingDependencyError("imageio-ffmpeg", "animate", "mp4 output") from None
        c.mpl().rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        return anim.FFMpegWriter(fps=fps, codec="libx264", extra_args=[  # yuv420p needs even sizes
            "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"])
    raise ArgumentError("out", str(path), "a file ending in .gif or .mp4")


def frame_indices(time: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Indices of the saved samples shown: one frame every ``speed / fps`` simulated seconds,
    the last sample always included."""
    if time.size == 0:
        return np.zeros(0, int)
    wanted = np.arange(time[0], time[-1], speed / fps)
    idx = np.unique(np.clip(np.searchsorted(time, wanted), 0, time.size - 1))
    return np.unique(np.append(idx, time.size - 1))


def _triangle(x, y, psi, length, half):
    cs, sn = np.cos(psi), np.sin(psi)
    pts = np.array([[length * 0.6, 0.0], [-length * 0.4, half], [-length * 0.4, -half]])
    return np.column_stack([x + cs * pts[:, 0] - sn * pts[:, 1], y + sn * pts[:, 0] + cs * pts[:, 1]])


def _check_options(fps, speed, dpi, trail) -> None:
    """Raise :class:`ArgumentError` unless fps, speed, dpi are finite > 0 and trail finite >= 0."""
    for name, value in (("fps", fps), ("speed", speed), ("dpi", dpi)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ArgumentError(name, value, "a finite number > 0")
    if not (np.isfinite(trail) and trail >= 0):
        raise ArgumentError("trail", trail, "a finite number >= 0 (s)")


def _view(pose, vsp, obs):
    """(x0, x1, y0, y1): the box around every AUV, VSP and obstacle, padded by 4 %."""
    xs = np.concatenate([pose[:, :, 0].ravel(), vsp[:, :, 0].ravel(), obs[:, 0] - obs[:, 2],
                         obs[:, 0] + obs[:, 2]])
    ys = np.concatenate([pose[:, :, 1].ravel(), vsp[:, :, 1].ravel(), obs[:, 1] - obs[:, 2],
                         obs[:, 1] + obs[:, 2]])
    pad = 0.04 * max(xs.max() - xs.min(), ys.max() - ys.min(), 1.0)
    return xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad


def _draw_static(ax, view, obs, r_s) -> list:
    """Limits, equal aspect and labels of ``ax``, and the obstacles with their R_s reach dotted;
    returns the (disc, reach) patches of each obstacle."""
    from matplotlib.patches import Circle

    x0, x1, y0, y1 = view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    discs = []
    for x, y, r in obs:
        discs.append((ax.add_patch(Circle((x, y), r, fc="0.75", ec="0.2", lw=0.8)),
                      ax.add_patch(Circle((x, y), r + r_s, fill=False, ec="0.4", lw=0.5,
                                          ls=":"))))
    return discs


def _moving_artists(ax, n, hull, cmap):
    """(trails, bodies, vsps, outline, stamp): the artists that each frame updates."""
    from matplotlib.patches import Polygon

    trails = [ax.plot([], [], color=cmap(i % 10), lw=0.8)[0] for i in range(n)]
    bodies = [ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=cmap(i % 10), ec="k",
                                   lw=0.4, zorder=5)) for i in range(n)]
    vsps = ax.plot([], [], "x", color="k", ms=3.5, mew=0.8, zorder=6, label="VSP")[0]
    outline = ax.add_patch(Polygon(np.zeros((max(len(hull), 1), 2)), closed=True, fill=False,
                                   ec="0.3", lw=0.7, ls="--", zorder=4))
    stamp = ax.text(0.01, 0.97, "", transform=ax.transAxes, va="top", fontsize=8,
                    bbox=dict(fc="white", ec="none", alpha=0.8))
    return trails, bodies, vsps, outline, stamp


def _frame_updater(artists, t, pose, vsp, idx, hull, trail, every, size):
    """The FuncAnimation callback that draws frame ``frame`` (saved sample ``idx[frame]``)."""
    trails, bodies, vsps, outline, stamp = artists
    length, half = size
    n = pose.shape[1]

    def update(frame):
        k = idx[frame]
        k_tail = int(np.searchsorted(t, t[k] - trail))
        for i in range(n):
            trails[i].set_data(pose[k_tail:k + 1:every, i, 0], pose[k_tail:k + 1:every, i, 1])
            bodies[i].set_xy(_triangle(pose[k, i, 0], pose[k, i, 1], pose[k, i, 2], length,
                                       half))
        vsps.set_data(vsp[k, :, 0], vsp[k, :, 1])
        if len(hull) >= 3:
            outline.set_xy(pose[k, hull, :2])
        stamp.set_text(f"t = {t[k]:6.1f} s")
        return trails + bodies + [vsps, outline, stamp]

    return update


def _with_obstacles(update, discs, ds, idx):
    """``update`` that also moves the obstacle discs to their centres at each frame's sample
    (dataset.obstacle_centres; fixed obstacles stay)."""
    from ..dataset import obstacle_centres

    track = obstacle_centres(ds)
    if not discs or not np.any(track != track[:1]):
        return update

    def moved(frame):
        out = update(frame)
        for k, (disc, reach) in enumerate(discs):
            disc.set_center(tuple(track[idx[frame], k]))
            reach.set_center(tuple(track[idx[frame], k]))
        return out + [p for pair in discs for p in pair]

    return moved


def _save(fig, update, frames: int, path: Path, writer, dpi, progress: bool) -> None:
    """Freeze the layout on the last frame, then write every frame to ``path`` (tqdm bar)."""
    from matplotlib.animation import FuncAnimation

    update(frames - 1)
    fig.canvas.draw()  # solve the layout once, on the widest time stamp, then freeze it
    fig.set_layout_engine("none")
    anim = FuncAnimation(fig, update, frames=frames, blit=False, repeat=False)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=frames, unit="frame", desc=f"animate {path.name}", file=sys.stderr)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        anim.save(path, writer=writer, dpi=dpi,
                  progress_callback=(lambda i, total: bar.update(1)) if bar else None)
    finally:
        if bar is not None:
            bar.close()


def animate(results, out, fps: float = 20.0, speed: float = 25.0, dpi: float = 100.0,
            trail: float = 30.0, method: str | None = None, progress: bool = True) -> Path:
    """Write an animation of one run to ``out`` (.gif or .mp4) and return its path.

    ``speed`` is simulated seconds per second of animation, ``trail`` the length of the
    trajectory tails (s). ``results`` is a Dataset, a Result or a mapping of them (``method``
    picks one; default CNL-FC).
    """
    _check_options(fps, speed, dpi, trail)
    path = Path(out)
    writer = _writer(path, fps)
    method, ds = c.main_run(c.as_runs(results), method)

    t = ds["time"].values
    pose = c.values(ds, "pose")
    vsp = ds["vsp_position"].values
    n = pose.shape[1]
    idx = frame_indices(t, fps, speed)
    obs = c.obstacles(ds)
    r_s = float(ds.attrs["safety_radius"])
    x0, x1, y0, y1 = view = _view(pose, vsp, obs)
    size = AUV_LENGTH * (x1 - x0), AUV_HALF_WIDTH * (x1 - x0)
    hull = c.hull_order(c.offsets(ds))
    cmap = c.mpl().colormaps["tab10"]
    every = max(1, int(round(0.5 / max(np.median(np.diff(t)) if t.size > 1 else 0.5, 1e-9))))

    with c.style():
        height = min(6.0, max(2.5, c.PAGE_WIDTH * (y1 - y0) / (x1 - x0) + 0.6))
        fig, axes = c.new_figure(c.PAGE_WIDTH, height)
        ax = axes[0, 0]
        discs = _draw_static(ax, view, obs, r_s)
        artists = _moving_artists(ax, n, hull, cmap)
        ax.set_title(f"{c.label(method, ds)}: AUVs (triangles), VSPs (x), formation outline "
                     "(dashed)")
        update = _with_obstacles(_frame_updater(artists, t, pose, vsp, idx, hull, trail,
                                                every, size), discs, ds, idx)
        _save(fig, update, len(idx), path, writer, dpi, progress)
    return path
