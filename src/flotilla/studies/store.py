"""The folder of a study: what is written when, so that a killed sweep loses at most the
points it was computing.

======================  ====================================================================
``study.toml``          the study file, copied in before anything runs
``study.json``          the manifest: format, flotilla version, the study's fingerprint (SHA-256
                        of its content: the base scenario as given, the overrides, the drawn
                        points, the methods and the seeds) and that content, the base
                        scenario (its text and file), the dimensions; written before
                        anything runs
``points/NNNNNN.json``  the runs of point NNNNNN (every method and seed): written through a
                        temporary file and a rename as soon as the point's last run finishes
                        (not fsynced: see :func:`write_json`)
``study.nc`` ...        the results, assembled from the point files when every point is there
======================  ====================================================================
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..errors import ArgumentError
from ..files import atomic_write
from .spec import Study, StudyError, load_study

#: What a study folder holds; a folder with any of them is not reused without --force.
STUDY_FILES = ("study.nc", "summary.csv", "runs.csv", "study.json", "study.toml", "points",
               "figures")
FORMAT = "flotilla-study"


def claim(out: Path, force: bool, files=STUDY_FILES, resume_hint: bool = True) -> None:
    """Refuse an output folder that holds results of a study (or is a file) unless ``force``,
    which deletes them first."""
    if out.exists() and not out.is_dir():
        raise ArgumentError("--out", str(out), "a folder (this is a file)")
    found = [n for n in files if (out / n).exists()]
    if found and not force:
        unfinished = resume_hint and (out / "points").is_dir() and not (out / "study.nc").exists()
        raise ArgumentError("--out", str(out), f"a folder without results (it holds "
                            f"{', '.join(found)}); pass --force to replace them, or choose "
                            "another folder" + (f" (flotilla sweep --resume {out} finishes "
                                                "its unfinished sweep)" if unfinished else ""))
    for n in found:
        if (out / n).is_dir():
            shutil.rmtree(out / n)
        else:
            (out / n).unlink()


def write_json(path: Path, content, sync: bool = True) -> None:
    """``content`` as JSON, through a temporary file and a rename; ``sync`` also fsyncs (see
    :func:`flotilla.files.atomic_write`). Without it the file survives any kill of the
    process (the rename is atomic) but maybe not a crash of the machine, which can leave it
    empty: the point files are written so (an fsync costs more than a short point), and a
    point file that does not read back is computed again."""
    text = json.dumps(content, indent=1, sort_keys=False) + "\n"
    if sync:
        atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
        return
    import os
    import tempfile

    from ..files import umask

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def manifest(study: Study) -> dict:
    """The content of ``study.json``."""
    from .. import __version__

    s = study.scenario
    return {"format": FORMAT, "flotilla_version": __version__,
            "fingerprint": study.fingerprint(), "study_file": study.file,
            "scenario": {"given": s.given, "text": s.text, "source": s.source, "name": s.name},
            "n_points": study.n_points, "methods": list(study.methods),
            "seeds": list(study.seeds), "dims": [name for name, _ in study.dims],
            "shape": list(study.shape), "content": study.content()}


class StudyFolder:
    """A study's output folder (see the module's table)."""

    def __init__(self, out: Path, head: dict):
        self.out = Path(out)
        self.head = head

    @property
    def points(self) -> Path:
        return self.out / "points"

    @classmethod
    def create(cls, out, study: Study, force: bool = False) -> "StudyFolder":
        """A new folder for ``study``: study.toml and study.json written, points/ empty."""
        out = Path(out)
        claim(out, force)
        out.mkdir(parents=True, exist_ok=True)
        (out / "points").mkdir()
        atomic_write(out / "study.toml",
                     lambda tmp: Path(tmp).write_text(study.text, encoding="utf-8"))
        head = manifest(study)
        write_json(out / "study.json", head)
        return cls(out, head)

    @classmethod
    def open(cls, out) -> "StudyFolder":
        """The folder of a sweep started before; refuses one that is not a study folder or
        was started by another flotilla version."""
        from .. import __version__

        out = Path(out)
        try:
            head = json.loads((out / "study.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise ArgumentError("--resume", str(out), "the folder of a flotilla sweep (with "
                                "study.json and study.toml)") from None
        if head.get("format") != FORMAT or not (out / "study.toml").is_file():
            raise ArgumentError("--resume", str(out), "the folder of a flotilla sweep (with "
                                "study.json and study.toml)")
        if head.get("flotilla_version") != __version__:
            raise ArgumentError("--resume", str(out), f"a sweep of flotilla {__version__} (it "
                                f"was started with {head.get('flotilla_version')}; results "
                                "of two versions are not mixed)")
        return cls(out, head)

    def study(self) -> Study:
        """The study of this folder, from its copied study file and its stored base scenario;
        refuses a copy that no longer gives the fingerprint the sweep was started with."""
        study = self.study_unchecked()
        self.check(study, str(self.out / "study.toml"))
        return study

    def check(self, study: Study, file: str) -> None:
        """Refuse a study other than the one this folder's sweep was started with, naming
        the first part that differs."""
        if study.fingerprint() == self.head["fingerprint"]:
            return
        stored = json.loads(json.dumps(self.head["content"]))
        for key, value in json.loads(json.dumps(study.content())).items():
            if stored.get(key) != value:
                raise StudyError(file, key, value, f"the {key} of the study {self.out} was "
                                 "started with (resume with that study, or start a new --out)")
        raise StudyError(file, "<study>", "<differs>", f"the study {self.out} was started "
                         "with (resume with that study, or start a new --out)")

    def study_unchecked(self) -> Study:
        """The study of the copied study file and the stored base scenario, named after the
        original study file."""
        from dataclasses import replace

        from ..scenario import from_dict

        sc = self.head["scenario"]
        base = from_dict(sc["given"], file=sc["source"], text=sc["text"], name=sc["name"])
        return replace(load_study(self.out / "study.toml", scenario=base),
                       file=self.head["study_file"])

    def done(self, runs_per_point: int) -> set[int]:
        """The points whose file is whole and belongs to this study (a file that does not is
        ignored, and computed again; the temporary file of a write that a kill interrupted
        is removed)."""
        out = set()
        for f in self.points.iterdir():
            if f.name.startswith(".") and f.name.endswith(".tmp"):
                f.unlink(missing_ok=True)
                continue
            try:
                rec = json.loads(f.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if (isinstance(rec, dict) and rec.get("fingerprint") == self.head["fingerprint"]
                    and len(rec.get("runs", ())) == runs_per_point
                    and f.name == point_name(rec.get("point", -1))):
                out.add(int(rec["point"]))
        return out

    def write_point(self, p: int, record: dict) -> None:
        write_json(self.points / point_name(p), {"format": "flotilla-study-point",
                                                  "fingerprint": self.head["fingerprint"],
                                                  "point": p, **record}, sync=False)

    def read_point(self, p: int) -> dict:
        return json.loads((self.points / point_name(p)).read_text(encoding="utf-8"))


def point_name(p: int) -> str:
    return f"{int(p):06d}.json"
