"""Command line: ``warpsph run SCENE.py ...``, ``warpsph validate [CASE ...]``, ``warpsph bench`` and
``warpsph info`` (also ``python -m warpsph``).

``run`` loads a scene script by path, calls its ``make_scene(**params)`` (``--set name=value``, values parsed as
Python literals, else kept as strings), builds the returned ``warpsph.Scene`` with ``--numerics name=value``
keywords (see ``warpsph.Numerics``) on ``--device`` and runs it, writing a USD cache.

``validate`` runs validation cases (``warpsph.validation.CASES``; default all) at ``--level``, with
``--numerics name=value`` keywords for their runs if given (e.g. ``solver=dfsph``), and writes
``report.md``, ``report.json`` and PNG figures into ``--out``; exit code 0 if every figure meets its tolerance,
1 if one does not, 2 for a usage error (e.g. a case that is unknown or not installed).
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import inspect
import math
import pathlib
import platform
import sys

PROG = "warpsph"
ATTRIBUTES = ("density", "pressure", "speed")


class CliError(Exception):
    """A usage error: printed as ``warpsph: error: <message>``, exit code 2."""


# ---- parsing helpers --------------------------------------------------------------------------------------------
def parse_value(text: str):
    """A Python literal (1, 0.02, True, None, (0, 1), 'x') if ``text`` is one, else the string itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def parse_assignments(items, option: str) -> dict:
    """``["a=1", "b=x"]`` -> ``{"a": 1, "b": "x"}``; a malformed item or a repeated name is a CliError."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise CliError(f"{option}: expected name=value with a Python identifier as name; got {item!r}")
        if name in out:
            raise CliError(f"{option}: {name!r} given more than once")
        out[name] = parse_value(value.strip())
    return out


def parse_attributes(text: str | None) -> tuple[str, ...]:
    if not text:
        return ()
    names = [a.strip() for a in text.split(",") if a.strip()]
    unknown = [a for a in names if a not in ATTRIBUTES]
    if unknown:
        raise CliError(f"--attributes: unknown attribute(s) {unknown}; allowed: {', '.join(ATTRIBUTES)}")
    return tuple(dict.fromkeys(names))  # unique, in the order given


def _positive(option: str, value: float, unit: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise CliError(f"{option} must be a positive number of {unit}; got {value:g}")
    return value


# ---- scene loading ----------------------------------------------------------------------------------------------
def load_scene_module(path: str):
    """Imports the scene script at ``path`` under a private module name; its folder is on sys.path meanwhile, so
    it may import helpers next to it."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise CliError(f"scene file {str(p)!r} does not exist" if not p.exists() else
                       f"scene {str(p)!r} is not a file")
    if p.suffix != ".py":
        raise CliError(f"scene file {str(p)!r} must be a Python script (.py)")
    name = f"_warpsph_scene_{p.stem}"
    spec = importlib.util.spec_from_file_location(name, p.resolve())
    if spec is None or spec.loader is None:
        raise CliError(f"cannot load scene file {str(p)!r}")
    module = importlib.util.module_from_spec(spec)
    folder = str(p.resolve().parent)
    sys.path.insert(0, folder)
    try:
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    finally:
        try:
            sys.path.remove(folder)
        except ValueError:
            pass
    if not callable(getattr(module, "make_scene", None)):
        raise CliError(f"scene file {str(p)!r} defines no make_scene(**params) function")
    return module


def scene_parameters(make_scene) -> tuple[list[str], bool]:
    """The keyword names make_scene accepts, and whether it takes **kwargs."""
    params, var_kw = [], False
    for prm in inspect.signature(make_scene).parameters.values():
        if prm.kind is inspect.Parameter.VAR_KEYWORD:
            var_kw = True
        elif prm.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY):
            params.append(prm.name)
    return params, var_kw


def make_scene_from(module, params: dict, scene_path: str):
    import warpsph as ws

    allowed, var_kw = scene_parameters(module.make_scene)
    unknown = [k for k in params if k not in allowed]
    if unknown and not var_kw:
        listing = ", ".join(allowed) if allowed else "(none: make_scene takes no parameters)"
        raise CliError(f"--set: unknown scene parameter(s) {', '.join(unknown)} for {scene_path}; "
                       f"allowed: {listing}")
    try:
        inspect.signature(module.make_scene).bind(**params)
    except TypeError as e:
        raise CliError(f"--set: {e}") from None
    try:
        scene = module.make_scene(**params)
    except (TypeError, ValueError) as e:  # TypeError: a value of the wrong kind, e.g. --set spacing=None
        call = ", ".join(f"{k}={v!r}" for k, v in params.items())
        raise CliError(f"make_scene({call}): {e}" + (" (check --set)" if params else "")) from None
    if not isinstance(scene, ws.Scene):
        raise CliError(f"make_scene() in {scene_path} must return a warpsph.Scene; got {type(scene).__name__}")
    return scene


def check_device(wp, device: str | None) -> str | None:
    """``--device`` must name a Warp device of this machine (None: CUDA if present, else CPU)."""
    if device is None:
        return None
    n_cuda = wp.get_cuda_device_count()
    names = ["cpu"] + (["cuda"] if n_cuda else []) + [f"cuda:{i}" for i in range(n_cuda)]
    if device not in names:
        hint = "" if n_cuda else " (no CUDA device is available here)"
        raise CliError(f"--device: unknown device {device!r}; available: {', '.join(names)}{hint}")
    return device


def check_numerics_names(numerics: dict) -> None:
    from .config import Numerics

    allowed = sorted(Numerics.__dataclass_fields__)
    unknown = [k for k in numerics if k not in allowed]
    if unknown:
        raise CliError(f"--numerics: unknown keyword(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}")


# ---- commands ---------------------------------------------------------------------------------------------------
def default_output(scene_path: str) -> pathlib.Path:
    return pathlib.Path.cwd() / f"{pathlib.Path(scene_path).stem}.usdc"


def format_summary(s: dict) -> str:
    wall = float(s.get("wall_time_s", 0.0))
    sim_s = float(s.get("simulated_s", 0.0))
    rate = f"{sim_s / wall:.4g}" if wall > 0 else "inf"
    rows = [
        ("particles", f"{s['particles']}"),
        ("boundary particles", f"{s['boundary_particles']}"),
        ("substeps", f"{s['substeps']}"),
        ("frames", f"{s['frames']}"),
        ("wall time", f"{wall:.3f} s"),
        ("simulated", f"{sim_s:g} s ({rate} simulated s per wall s)"),
        ("clamped particles", f"{s['clamped']}"),
        ("inside obstacles", f"{s.get('obstacle_penetrations', 0)} (most at one check)"),
    ]
    for name in ("density", "divergence"):
        if f"{name}_iterations" in s:
            text = f"{s[f'{name}_iterations']} ({s[f'{name}_iterations_per_substep']:.2f} per substep)"
            per_frame = s.get(f"frame_{name}_iterations") or []
            if per_frame:
                text += (f"; per frame {min(per_frame)} to {max(per_frame)} "
                         f"(mean {sum(per_frame) / len(per_frame):.1f})")
            rows.append((f"{name} solver iterations", text))
    rows += [
        ("output", f"{s['output']}" if s.get("output") else "none"),
        ("device", f"{s['device']}" + ("" if "frame_graphs" not in s else
                                        ", frame graphs" if s["frame_graphs"] else ", no frame graphs")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k + ':':<{width + 1}} {v}" for k, v in rows)


def cmd_run(args) -> int:
    duration = _positive("--duration", args.duration, "seconds")
    fps = _positive("--fps", args.fps, "frames per second")
    params = parse_assignments(args.set, "--set")
    numerics = parse_assignments(args.numerics, "--numerics")
    attributes = parse_attributes(args.attributes)

    out = args.out
    if out is None:
        out = default_output(args.scene)
    elif out.strip().lower() == "none":
        out = None
    if attributes and out is None:
        raise CliError("--attributes: needs an output file; it cannot be used with --out none")

    import warp as wp

    if args.quiet:
        _silence_warp(wp)
    from . import usd as _usd

    if out is not None:
        out = _usd.check_output_path(out)  # before any simulation: extension, folder exists and is writable
    from .simulation import frame_count

    try:
        frame_count(duration, fps)  # before the scene is built
    except ValueError as e:
        raise CliError(f"--duration/--fps: {e}") from None

    device = check_device(wp, args.device)
    check_numerics_names(numerics)
    module = load_scene_module(args.scene)
    scene = make_scene_from(module, params, args.scene)
    try:
        sim = scene.build(device=device, **numerics)
    except ValueError as e:
        first = str(e).split(" ", 1)[0].rstrip(":")
        raise CliError(f"--numerics {first}: {e}" if first in numerics else str(e)) from None
    if not args.quiet:
        print(f"{PROG}: {args.scene}: {sim.fluid_count} particles, {sim.model.boundary_count} boundary particles "
              f"on {sim.model.device}; {duration:g} s at {fps:g} fps -> {out if out is not None else 'no output'}",
              file=sys.stderr)
    if args.frame_graphs is not None:  # else Simulation's default (on on CUDA)
        sim.frame_graphs = args.frame_graphs
    summary = sim.run(duration=duration, fps=fps, out=out, attributes=attributes, progress=not args.quiet)
    print(f"{PROG}: summary")
    print(format_summary(summary))
    return 0


def cmd_bench(args) -> int:
    from .benchmark import run as _run_bench

    return _run_bench(args)


def cmd_validate(args) -> int:
    from .validation import CASES, MAX_LEVEL, CaseUnavailable, load_case

    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        raise CliError(f"validate: unknown case(s) {', '.join(unknown)}; available: {', '.join(CASES)}")
    if not 0 <= args.level <= MAX_LEVEL:
        raise CliError(f"--level must be an integer in [0, {MAX_LEVEL}]; got {args.level}")
    import warp as wp

    _silence_warp(wp)
    device = check_device(wp, args.device)
    numerics = parse_assignments(args.numerics, "--numerics")
    check_numerics_names(numerics)
    out = pathlib.Path(args.out)
    names = list(dict.fromkeys(args.cases)) or list(CASES)
    modules = {}
    for name in names:
        try:
            modules[name] = load_case(name)
        except CaseUnavailable as e:
            if args.cases:  # asked for by name: an error
                raise CliError(str(e)) from None
            print(f"{PROG} validate: skipped: {e}", file=sys.stderr)
    from .errors import SimulationDiverged
    from .validation._common import numerics_tag
    from .validation.report import CaseResult, write_report

    tag = numerics_tag(numerics)
    extra = {"numerics": numerics} if numerics else {}
    results = []
    for name, module in modules.items():
        print(f"{PROG} validate: {name}{tag} (level {args.level}) ...", file=sys.stderr, flush=True)
        if numerics and "numerics" not in inspect.signature(module.run).parameters:
            message = f"validate: case {name!r} takes no --numerics (its run() has no numerics keyword)"
            if args.cases:
                raise CliError(message)
            print(f"{PROG} validate: skipped: {message}", file=sys.stderr)
            continue
        try:
            case_results = module.run(level=args.level, device=device, out_dir=out, **extra)
        except SimulationDiverged as e:
            case_results = [CaseResult(case=f"{name}{tag}", metric="simulation diverged", value=math.inf,
                                       tolerance=0.0, definition=str(e), spacing=math.nan, particles=0,
                                       wall_time=math.nan, device=str(device), details=dict(extra))]
        except ValueError as e:
            if not numerics:
                raise
            # the numerics do not fit this case (e.g. DFSPH with continuity density): a usage error when
            # the case was asked for by name, else the case is skipped and the others run
            message = f"validate: {name}{tag}: {e}"
            if args.cases:
                raise CliError(message) from None
            print(f"{PROG} validate: skipped: {message}", file=sys.stderr)
            continue
        for r in case_results:
            mark = "ok  " if r.passed else "FAIL"
            print(f"  {mark} {r.case:<40} {r.metric} = {r.value:.4g} (tolerance {r.tolerance:.3g}; dx = "
                  f"{r.spacing:.4g} m, {r.particles} particles, {r.wall_time:.1f} s on {r.device})")
        results += case_results
    if not results:
        raise CliError("validate: no case could be run")
    md, js = write_report(results, out)
    failed = [r.case for r in results if not r.passed]
    print(f"{PROG} validate: {len(results) - len(failed)}/{len(results)} within tolerance; report: {md}, {js}")
    return 1 if failed else 0


def _silence_warp(wp) -> None:
    """No Warp banner or module-load messages (warnings and errors still show)."""
    if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    else:  # older Warp
        wp.config.quiet = True


def _version(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _gib(n) -> str:
    return f"{n / 2 ** 30:.1f} GiB"


def cmd_info(args) -> int:
    import numpy as np
    import warp as wp

    import warpsph

    _silence_warp(wp)
    lines = [f"warpsph  {warpsph.__version__}",
             f"python   {platform.python_version()} ({sys.executable})",
             f"warp     {wp.__version__}",
             f"numpy    {np.__version__}"]
    try:
        from pxr import Usd  # lazy: only needed for USD output

        v = ".".join(str(x) for x in Usd.GetVersion())
        dist = _version("usd-core")
        lines.append(f"usd-core {dist if dist else v} (pxr {v})")
    except ImportError:
        lines.append("usd-core not installed")
    wp.init()
    lines.append("devices:")
    for d in wp.get_devices():
        desc = f"  {d.alias:<8}"
        if d.is_cuda:
            extra = [str(getattr(d, "name", ""))]
            total = getattr(d, "total_memory", None)
            if total:
                extra.append(f"{_gib(total)} total")
            free = getattr(d, "free_memory", None)
            if free:
                extra.append(f"{_gib(free)} free")
            arch = getattr(d, "arch", None)
            if arch:
                extra.append(f"sm_{arch}")
            desc += " " + ", ".join(e for e in extra if e)
        else:
            desc += f" {getattr(d, 'name', 'CPU')}"
        lines.append(desc)
    if wp.get_cuda_device_count() == 0:
        lines.append("  (no CUDA device: simulations run on the CPU)")
    print("\n".join(lines))
    return 0


# ---- entry point ------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Smoothed Particle Hydrodynamics on NVIDIA Warp.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    run = sub.add_parser("run", help="simulate a scene script and write a USD cache",
                         description="Loads SCENE.py, calls its make_scene(**params), builds the scene and runs it.")
    run.add_argument("scene", metavar="SCENE.py", help="path of a Python file defining make_scene(**params)")
    run.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0, ... (default: CUDA if present)")
    run.add_argument("--duration", type=float, default=1.0, help="simulated time in s (default 1.0)")
    run.add_argument("--fps", type=float, default=30.0, help="frames per second of the output (default 30)")
    run.add_argument("--out", default=None, metavar="PATH",
                     help="USD cache to write (.usd/.usda/.usdc; default <scene stem>.usdc in the current "
                          "directory; 'none' writes nothing)")
    run.add_argument("--set", action="extend", nargs="+", default=[], metavar="NAME=VALUE",
                     help="a make_scene parameter (value parsed as a Python literal, else a string)")
    run.add_argument("--numerics", action="extend", nargs="+", default=[], metavar="NAME=VALUE",
                     help="a Scene.build keyword, e.g. kernel=cubic alpha=0.05 (see warpsph.Numerics)")
    run.add_argument("--attributes", default=None, metavar="LIST",
                     help=f"comma-separated per-particle primvars to write: {','.join(ATTRIBUTES)}")
    run.add_argument("--quiet", action="store_true", help="no progress bar or Warp messages")
    graphs = run.add_mutually_exclusive_group()
    graphs.add_argument("--frame-graphs", dest="frame_graphs", action="store_const", const=True, default=None,
                        help="replay captured graphs of substeps (Simulation.frame_graphs = True; default: on on CUDA, "
                             "off on the CPU)")
    graphs.add_argument("--no-frame-graphs", dest="frame_graphs", action="store_const", const=False,
                        help="launch every substep's kernels from Python instead of replaying captured graphs of "
                             "substeps (Simulation.frame_graphs = False; for comparison and debugging)")
    run.set_defaults(func=cmd_run)

    bench = sub.add_parser("bench", help="time substeps of a dam break against Warp's SPH example",
                           description="Times full substeps of a dam break of about N fluid particles, and Warp's "
                                       "example kernels on the same positions (see warpsph/benchmark.py).")
    from .benchmark import add_arguments as _bench_arguments

    _bench_arguments(bench)
    bench.set_defaults(func=cmd_bench)
    from .validation import CASES

    val = sub.add_parser("validate", help="run validation cases and write a report",
                         formatter_class=argparse.RawDescriptionHelpFormatter,
                         epilog="cases:\n" + "\n".join(f"  {k:<12} {v[1]}" for k, v in CASES.items()),
                         description="Runs validation cases against experiments and exact solutions and writes "
                                     "report.md, report.json and PNG figures (with matplotlib) into --out. Exit code "
                                     "0: every figure within its tolerance; 1: some are not.")
    val.add_argument("cases", nargs="*", metavar="CASE", help="case names (default: all registered cases)")
    val.add_argument("--device", default=None, help="Warp device: cpu, cuda, cuda:0, ... (default: CUDA if present)")
    val.add_argument("--level", type=int, default=0,
                     help="resolution level: 0 = coarse (CI), 1, 2 = finer, 3 = GPU-sized; levels >= 1 also run the "
                          "coarser levels of convergence cases for self-convergence (default 0)")
    val.add_argument("--numerics", action="append", metavar="NAME=VALUE",
                     help="Scene.build keyword for every case's runs, e.g. solver=dfsph (repeatable; see "
                          "warpsph.Numerics); marked in the case names as [dfsph]")
    val.add_argument("--out", default="validation-report", metavar="DIR",
                     help="folder for the report and figures (default ./validation-report)")
    val.set_defaults(func=cmd_validate)

    info = sub.add_parser("info", help="print versions and Warp devices")
    info.set_defaults(func=cmd_info)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a usage error (2)
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 2)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        from .errors import SimulationDiverged

        if isinstance(e, SimulationDiverged):
            print(f"{PROG}: error: {e}", file=sys.stderr)
            return 1
        if isinstance(e, OSError):  # a write that failed: disk full, folder removed, permissions
            where = f": {e.filename}" if e.filename else ""
            print(f"{PROG}: error: {e.strerror or e}{where}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
