"""flotilla paper writes every promised file; flotilla plot on one run; flotilla animate."""

import sys

import pytest

pytest.importorskip("matplotlib")

from flotilla.cli import main  # noqa: E402
from flotilla.errors import ArgumentError, MissingDependencyError  # noqa: E402
from flotilla.plotting.animation import animate, frame_indices  # noqa: E402

FIGS = [f"fig{n:02d}" for n in range(2, 14)]


def test_paper_writes_every_promised_file(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--duration", "20", "--out", str(out), "--quiet"]) == 0
    for method in ("CNL-FC", "CNL", "NNL"):
        assert (out / method / "metrics.json").is_file()
        assert (out / method / "result.nc").is_file()
    for name in FIGS:
        for ext in ("png", "pdf"):
            assert (out / "figures" / f"{name}.{ext}").stat().st_size > 1000, name
    text = (out / "report.md").read_text()
    for name in FIGS:
        assert f"(figures/{name}.png)" in text
    assert "## Comparison with the paper" in text and "42.46" in text
    # criteria stated, readers sent to the project's own docs, no path of this machine
    assert "A row \"agrees\" when our number meets the criterion of its kind" in text
    assert "READING.md" not in text and "../shared" not in text
    assert "(bundled scenario `paper`)" in text and "site-packages" not in text
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        f"{n}.{e}" for n in FIGS for e in ("png", "pdf"))


def test_paper_without_matplotlib_refuses_unless_no_figures(tmp_path, monkeypatch, capsys):
    """matplotlib is a dependency; where it is missing, `paper` refuses before running
    (exit 2, one line saying what to do) unless --no-figures, which writes the report."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    out = tmp_path / "paper"
    assert main(["paper", "--duration", "2", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "pip install matplotlib" in err and "--no-figures" in err and not out.exists()
    assert main(["paper", "--duration", "2", "--out", str(out), "--quiet",
                 "--no-figures"]) == 0
    assert "Figures not written (--no-figures)" in (out / "report.md").read_text()
    assert not (out / "figures").exists()


@pytest.fixture(scope="module")
def run_dir(paper_runs, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    paper_runs["NNL"].save(d)
    return d


def test_plot_single_method_result(run_dir, tmp_path):
    out = tmp_path / "figs"
    assert main(["plot", str(run_dir), "--out", str(out), "--format", "png", "--quiet"]) == 0
    assert sorted(p.stem for p in out.iterdir()) == FIGS
    assert all(p.suffix == ".png" for p in out.iterdir())


def test_plot_default_folder_and_agent(run_dir):
    assert main(["plot", str(run_dir), "--agent", "3", "--format", "svg", "--quiet"]) == 0
    assert (run_dir / "figures" / "fig13.svg").is_file()


def test_plot_errors(tmp_path, run_dir, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "no result.nc" in capsys.readouterr().err
    assert main(["plot", str(run_dir), "--agent", "11", "--out", str(tmp_path / "x")]) == 2
    assert "agent = 11" in capsys.readouterr().err


def test_animate_gif(run_dir, tmp_path):
    from PIL import Image

    out = tmp_path / "fleet.gif"
    # 20 s at 8 simulated s per second and 1 frame per second: frames at 0, 8, 16 and 20 s
    assert main(["animate", str(run_dir), "--out", str(out), "--speed", "8", "--fps", "1",
                 "--dpi", "40", "--quiet"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 4


def test_animate_errors(run_dir, tmp_path, monkeypatch, capsys):
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "a.avi"), "--quiet"]) == 2
    assert ".gif or .mp4" in capsys.readouterr().err
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "a.gif"), "--method", "CNL",
                 "--quiet"]) == 2
    assert "no result for it" in capsys.readouterr().err
    with pytest.raises(ArgumentError, match="fps = 0"):
        animate(run_dir, tmp_path / "a.gif", fps=0)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(MissingDependencyError, match=r"flotilla\[animate\]"):
        animate(run_dir, tmp_path / "a.mp4")


def test_animate_mp4(paper_runs, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = animate(paper_runs["CNL-FC"], tmp_path / "fleet.mp4", fps=2, speed=10, dpi=40,
                  progress=False)
    assert out.stat().st_size > 1000
    assert out.read_bytes()[4:8] == b"ftyp"


def test_frame_indices():
    import numpy as np

    t = np.arange(0, 10.01, 0.1)
    idx = frame_indices(t, fps=2, speed=2)  # one frame per simulated second
    np.testing.assert_allclose(t[idx], np.arange(0, 10.01, 1.0), atol=1e-9)
    assert frame_indices(np.zeros(0), 1, 1).size == 0


def test_compile_notice_only_when_compiling(monkeypatch, capsys):
    """The first-run line appears when the engine is not compiled and the first chunk is slow,
    never when it is compiled (a slow chunk of a large fleet is not a compile) or fast."""
    from flotilla import cli

    monkeypatch.setattr(cli, "_compiled", lambda batch=False: False)
    notice = cli._CompileNotice(False, delay=0.05)
    notice._timer.join(10.0)  # the first chunk is late: the timer fires (no sleep to guess)
    notice.first()
    assert "compiling the simulator" in capsys.readouterr().err
    notice = cli._CompileNotice(False, delay=0.2)
    timer = notice._timer
    notice.first()  # the first chunk came back in time
    timer.join(10.0)
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(cli, "_compiled", lambda batch=False: True)
    notice = cli._CompileNotice(False, delay=0.05)
    assert notice._timer is None  # compiled: no timer at all
    notice.first()
    assert capsys.readouterr().err == ""
    assert cli._CompileNotice(True, delay=0.0)._timer is None  # --quiet
