"""The command line (warpsph.cli): tiny 2D dam breaks on the CPU, run in-process through ``main``."""

import pathlib
import subprocess
import sys

import pytest

from warpsph import cli
from warpsph.cli import arguments

ROOT = pathlib.Path(__file__).resolve().parents[2]
DAM_BREAK = str(ROOT / "scenes" / "dam_break.py")
TINY = ["--set", "spacing=0.02", "dim=2", "--duration", "0.02", "--fps", "100", "--device", "cpu"]
TINY_FRAMES = 3  # duration * fps + 1


def run_cli(capsys, *args):
    rc = cli.main(["run", DAM_BREAK, *TINY, *args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_run_writes_usd_and_prints_summary(tmp_path, capsys):
    from warpsph.io.usd import read_frames

    out_path = tmp_path / "dam.usdc"
    rc, out, err = run_cli(capsys, "--out", str(out_path), "--attributes", "density,pressure,speed")
    assert rc == 0, err
    assert out_path.is_file()
    frames = read_frames(out_path)
    assert len(frames) == TINY_FRAMES
    assert len(frames[0]["positions"]) == 50  # (0.1 / 0.02) x (0.2 / 0.02) fluid particles
    for name in ("density", "pressure", "speed"):
        assert name in frames[-1]
    for label in ("particles:", "boundary particles:", "substeps:", "frames:", "wall time:",
                  "simulated s per wall s", "clamped particles:", "peak speed:", "output:", "device:"):
        assert label in out, label
    assert "m/s (the divergence guard's limit" in out
    assert "frames:             3" in out
    assert str(out_path) in out
    assert "cpu" in out
    assert "frame 2/2" in err  # the progress bar (not --quiet)


def test_default_output_is_scene_stem_in_cwd(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "--quiet")
    assert rc == 0, err
    assert (tmp_path / "dam_break.usdc").is_file()
    assert "frame 2/2" not in err  # --quiet: no progress bar


def test_out_none_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "--out", "none", "--quiet", "--numerics", "kernel=cubic", "alpha=0.05")
    assert rc == 0, err
    assert list(tmp_path.iterdir()) == []
    assert "output:             none" in out


@pytest.mark.parametrize("args, expected", [((), "no frame graphs"), (("--frame-graphs",), "frame graphs"),
                                            (("--no-frame-graphs",), "no frame graphs")])
def test_frame_graph_flags(tmp_path, capsys, monkeypatch, args, expected):
    """Without a flag the run keeps Simulation's default (off on the CPU); --frame-graphs / --no-frame-graphs force
    it (the absence of --no-frame-graphs alone turns graphs on neither on the CPU nor for DFSPH)."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "--out", "none", "--quiet", *args)
    assert rc == 0, err
    device_line = next(line for line in out.splitlines() if line.strip().startswith("device:"))
    assert device_line.rstrip().endswith(", " + expected), device_line


@pytest.mark.parametrize("args, words", [
    (["--duration", "-1"], ["--duration", "positive"]),
    (["--fps", "0"], ["--fps", "positive"]),
    (["--set", "nonsense=1"], ["--set", "nonsense", "allowed", "spacing", "height_ratio"]),
    (["--device", "cuda:99"], ["--device", "cuda:99", "cpu"]),
    (["--numerics", "kernel=bogus"], ["--numerics", "kernel", "bogus"]),
    (["--numerics", "nope=1"], ["--numerics", "nope", "allowed"]),
    (["--set", "height_ratio=-1"], ["make_scene(", "height_ratio=-1", "--set"]),  # ValueError from warpsph
    (["--set", "spacing=0.5"], ["--set", "spacing", "more than once"]),
    (["--out", "cache.txt"], ["out", ".usdc"]),
    (["--attributes", "density,colour"], ["--attributes", "colour"]),
    (["--set", "spacing"], ["--set", "name=value"]),
    (["--set", "height_ratio=None"], ["make_scene(", "height_ratio=None", "--set"]),  # a TypeError in the scene
    (["--duration", "1e308"], ["--duration", "fps", "frames"]),
    (["--duration", "0.001"], ["--duration", "at least one frame"]),
])
def test_bad_options_exit_2_with_message(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, *args)
    assert rc == 2
    assert err.startswith("warpsph: error: ") or "\nwarpsph: error: " in err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert list(tmp_path.iterdir()) == []  # validated before anything is written


def test_failed_write_is_an_error_message(tmp_path, capsys, monkeypatch):
    """An OSError while writing (disk full, folder removed) ends the run with exit status 1 and a one-line error,
    not a traceback."""
    from warpsph.simulation import Simulation

    def full_disk(self, writers, frame, attributes):
        raise OSError(28, "No space left on device", str(tmp_path / "c.usdc"))

    monkeypatch.setattr(Simulation, "_write_frame", full_disk)
    rc, out, err = run_cli(capsys, "--out", str(tmp_path / "c.usdc"), "--quiet")
    assert rc == 1 and "Traceback" not in err
    assert "warpsph: error: No space left on device: " in err and "c.usdc" in err


def test_bad_scene_files(tmp_path, capsys):
    assert cli.main(["run", str(tmp_path / "missing.py")]) == 2
    assert "does not exist" in capsys.readouterr().err
    script = tmp_path / "empty_scene.py"
    script.write_text("x = 1\n")
    assert cli.main(["run", str(script), "--out", "none"]) == 2
    assert "make_scene" in capsys.readouterr().err
    script.write_text("def make_scene():\n    return 42\n")
    assert cli.main(["run", str(script), "--out", "none"]) == 2
    assert "warpsph.Scene" in capsys.readouterr().err


def test_parse_value():
    assert arguments.parse_value("0.02") == 0.02
    assert arguments.parse_value("2") == 2
    assert arguments.parse_value("True") is True
    assert arguments.parse_value("None") is None
    assert arguments.parse_value("(0.0, -9.81)") == (0.0, -9.81)
    assert arguments.parse_value("cubic") == "cubic"
    assert arguments.parse_assignments(["a=1", "b=x y"], "--set") == {"a": 1, "b": "x y"}


def test_info_without_pxr(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)  # makes `import pxr` raise ImportError
    assert cli.main(["info"]) == 0
    out = capsys.readouterr().out
    assert "usd-core not installed" in out
    assert "warp" in out and "numpy" in out and "cpu" in out


def test_python_m_warpsph_info():
    res = subprocess.run([sys.executable, "-m", "warpsph", "info"], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert res.returncode == 0, res.stderr
    for word in ("python", "warp", "numpy", "usd-core", "devices:", "cpu"):
        assert word in res.stdout, word
    assert "Traceback" not in res.stderr


def test_version_prints_the_package_version(capsys):
    import warpsph

    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"warpsph {warpsph.__version__}"


@pytest.mark.parametrize("verbose", [False, True])
def test_warps_own_messages_show_only_with_verbose(verbose):
    """Warp prints its banner and a "Module ... load" line per module (Warp 1.20 at its INFO log level, which
    wp.config.quiet alone does not silence): the command line hides them unless --verbose is given; the run's
    progress lines show either way."""
    args = [sys.executable, "-m", "warpsph", *(["--verbose"] if verbose else []), "run", DAM_BREAK, *TINY,
            "--out", "none"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    output = done.stdout + done.stderr  # Warp prints to stdout, the progress goes to stderr
    assert ("Module " in output) == verbose, output
    assert "frame 2/2" in done.stderr
