"""The bad-input corpus: realistic mistakes in scenario files, through the command line.

Each file in ``tests/data/bad/`` holds one mistake and, on its first line, the message
expected for it (``# expect: KEY = VALUE: ALLOWED``, the file name prefix left out). Inputs
that cannot be committed (50 MB, binary garbage, an unreadable file, a directory, no file)
are made at test time (``GENERATED``). For every one of them ``flotilla check`` and
``flotilla run`` exit with code 2 and one line on standard error naming file, key, value and
what is allowed, print nothing on standard output, and ``run`` writes nothing. The corpus runs
in-process (``flotilla.cli.main``); a few subprocess runs check that no traceback escapes.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import flotilla
from flotilla.cli import main
from flotilla.scenario import MAX_AGENTS, MAX_FILE_BYTES
from killing import child_env

CORPUS_DIR = Path(__file__).parent / "data" / "bad"
CORPUS = sorted(CORPUS_DIR.glob("*.toml"))
EXIT_INPUT = 2


def expected(path: Path) -> str:
    first = path.read_bytes().split(b"\n", 1)[0].decode("utf-8")
    assert first.startswith("# expect: "), f"{path.name}: first line must be '# expect: ...'"
    return first[len("# expect: "):]


def _limit():
    return f"a scenario file of at most {MAX_FILE_BYTES} bytes ({MAX_FILE_BYTES / 2**20:g} MiB)"


def _fifty_megabytes(path: Path) -> str:
    with open(path, "wb") as fh:  # a sparse 50 MB file of "[simulation]"-looking padding
        fh.write(b"[simulation]\n")
        fh.truncate(50 * 2**20)
    return f"<file> = '{50 * 2**20} bytes': {_limit()}"


def _garbage(path: Path) -> str:
    # Seeded, so the first invalid UTF-8 byte is always the same one.
    import numpy as np

    data = np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    path.write_bytes(data)
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        return f"<file> = 'byte {exc.start}': UTF-8 text"
    raise AssertionError("the seeded garbage happens to be UTF-8")


def _utf16(path: Path) -> str:
    path.write_bytes("[simulation]\nduration = 100.0\n".encode("utf-16"))  # with a BOM
    return "<file> = 'byte 0': UTF-8 text"


def _zero_bytes(path: Path) -> str:
    path.write_bytes(b"")
    return ("<file> = 'no sections or keys': a scenario with at least one section or key "
            "(the paper's scenario is the bundled name 'paper')")


def _directory(path: Path) -> str:
    path.mkdir()
    return f"<file> = {str(path)!r}: a file, not a directory"


def _missing(path: Path) -> str:
    return f"<file> = {str(path)!r}: an existing TOML file or a bundled scenario (fleet100, paper, survey4)"


def _too_many_agents(path: Path) -> str:
    rows = ", ".join(f"[{10.0 + i}, 0.0]" for i in range(MAX_AGENTS + 1))
    path.write_text(f"[formation]\noffsets = [{rows}]\n")
    return f"formation.offsets = '<{MAX_AGENTS + 1} rows>': at most {MAX_AGENTS} rows"


def _deep_inline_tables(path: Path) -> str:
    # Deeper than tomllib's own recursion allows: its RecursionError becomes a ScenarioError.
    path.write_text("[simulation]\ndt = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n")
    return "<syntax> = 'deep nesting': valid TOML of sane depth"


def _long_line(path: Path) -> str:
    path.write_text("[simulation]\nmethod = '" + "CNL" * 100_000 + "'\n")
    shown = repr("CNL" * 100_000)[:77] + "..."  # ScenarioError shortens values to 80 characters
    return f"simulation.method = {shown}: one of 'CNL-FC', 'CNL', 'NNL'"


#: Inputs made at test time: (id, maker(path) -> expected message tail).
GENERATED = [
    ("fifty-megabytes", _fifty_megabytes),
    ("binary-garbage", _garbage),
    ("utf16-with-bom", _utf16),
    ("zero-bytes", _zero_bytes),
    ("directory", _directory),
    ("missing-file", _missing),
    ("too-many-agents", _too_many_agents),
    ("deep-inline-tables", _deep_inline_tables),
    ("very-long-value", _long_line),
]


def assert_refused(argv_tail, path, message, tmp_path, capsys):
    """check and run both exit 2 with exactly one line and write nothing."""
    line = f"flotilla: invalid scenario: {path}: {message}"
    assert main(["check", str(path)]) == EXIT_INPUT
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.splitlines() == [line]
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"] + argv_tail) == EXIT_INPUT
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.splitlines() == [line]
    assert not out.exists()


def test_corpus_is_large_enough_and_annotated():
    assert len(CORPUS) >= 60
    for path in CORPUS:
        assert expected(path), path.name


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_corpus_file(path, tmp_path, capsys):
    assert_refused([], path, expected(path), tmp_path, capsys)


@pytest.mark.parametrize("make", [g[1] for g in GENERATED], ids=[g[0] for g in GENERATED])
def test_generated_bad_input(make, tmp_path, capsys):
    path = tmp_path / "scenario.toml"
    message = make(path)
    assert_refused([], path, message, tmp_path, capsys)


def test_corpus_errors_carry_their_parts():
    # The one line is the error's four parts; a few files, one per kind of part.
    for name, key in (("dt-zero", "simulation.dt"), ("obstacles-overlap", "obstacle[1].center"),
                      ("nested-tables-deep", "formation.offsets")):
        path = CORPUS_DIR / f"{name}.toml"
        with pytest.raises(flotilla.ScenarioError) as exc:
            flotilla.load_scenario(path)
        assert (exc.value.file, exc.value.key) == (str(path), key)
        assert str(exc.value) == f"{path}: {expected(path)}"


def test_the_corpus_mistakes_are_one_change_from_a_good_file():
    # Guard against a corpus file failing for a reason other than its own mistake: the
    # mistake-free twins of a few files load.
    fixes = {
        "key-typo-duraton": ("duraton", "duration"),
        "section-typo-controler": ("controler", "controller"),
        "method-underscore": ("CNL_FC", "CNL-FC"),
        "obstacles-overlap": ("530.0", "570.0"),
        "initial-heading-in-degrees": ("90.0]", "1.5]"),
        "string-for-number": ('"500"', "500.0"),
    }
    for name, (bad, good) in fixes.items():
        text = (CORPUS_DIR / f"{name}.toml").read_text()
        flotilla.parse_scenario(text.replace(bad, good), file=name)


def _without_file_mode_override():
    """Drop CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the bounding set (prctl
    PR_CAPBSET_DROP) in the child before it runs Python: root then obeys file modes like any
    user, so a mode-000 file is really unreadable to it (chmod alone does not stop root)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH (linux/capability.h)
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # 24 = PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def test_unreadable_file(tmp_path, capsys):
    path = tmp_path / "secret.toml"
    path.write_text("[simulation]\nduration = 10.0\n")
    path.chmod(0)
    line = (f"flotilla: invalid scenario: {path}: <file> = {str(path)!r}: "
            "a readable file (Permission denied)")
    if os.geteuid() != 0:  # an ordinary user cannot read a mode-000 file: in-process
        assert_refused([], path, line.split(f"{path}: ", 1)[1], tmp_path, capsys)
        return
    out = tmp_path / "out"
    for argv in (["check", str(path)], ["run", str(path), "--out", str(out), "--quiet"]):
        proc = subprocess.run([sys.executable, "-m", "flotilla.cli"] + argv, capture_output=True,
                              text=True, timeout=300, env=child_env(),
                              preexec_fn=_without_file_mode_override)
        assert (proc.returncode, proc.stdout, proc.stderr.splitlines()) == (EXIT_INPUT, "", [line])
    assert not out.exists()


@pytest.mark.parametrize("name", ["syntax-yaml", "obstacles-overlap"])
def test_no_traceback_in_a_real_process(name, tmp_path):
    path = CORPUS_DIR / f"{name}.toml"
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "flotilla.cli", "run", str(path), "--out",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=300,
                          env=child_env())
    assert proc.returncode == EXIT_INPUT
    assert proc.stderr.splitlines() == [f"flotilla: invalid scenario: {path}: {expected(path)}"]
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert not out.exists()
