"""Command line: ``python -m taichi_mps [SCENE] [options]`` runs a scene.

Subcommands: ``run`` (the default), ``render``, ``plot``, ``bench``, ``validate``.  One
handler, :func:`main`, turns every failure into a one-paragraph message, never a raw
traceback.  Exit status: 0 completed; 2 bad input (scene, arguments, files, existing
output, checkpoint, memory: :class:`~taichi_mps.errors.InputError` and filesystem
errors); 3 the run diverged or could not write its outputs; 130 / 143 / 129 stopped by
SIGINT (Ctrl-C) / SIGTERM / SIGHUP; 1 an internal error (the message gives the path of
the full traceback).
"""
import argparse
import os
import signal
import sys
import tempfile
import traceback

from ..errors import InputError, UsageError
from ..scene.catalog import DEFAULT_SCENE, resolve_scene
from .args import Interrupted, Parser, backend_args, non_negative, positive

SUBCOMMANDS = ("run", "render", "plot", "bench", "validate", "sweep")
COMMANDS_HELP = """commands (python -m taichi_mps COMMAND --help for each):
  [run] SCENE   run a scene (the default command)
  validate      the validation cases against their references (reports and the results table)
  sweep         one scene over a set of values, in parallel or on a Dask cluster
  render        frames and video again from a run's snapshots
  plot          a run's probe plots
  bench         timing table of fixed benchmark cases (and --check: each survives its run)"""


def run_parser():
    p = Parser(prog="python -m taichi_mps", description="Run an MPS scene.", epilog=COMMANDS_HELP,
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", nargs="?", default=DEFAULT_SCENE,
                   help=f"scene file or shipped scene name (default {DEFAULT_SCENE})")
    backend_args(p)
    p.add_argument("--end-time", type=positive, help="simulated seconds (overrides run.end_time)")
    p.add_argument("--out", help="output folder (default renders/<scene>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scene key, e.g. --set numerics.source=pnd (repeatable)")
    p.add_argument("--no-render", action="store_true", help="no frames and no video")
    p.add_argument("--renderer", choices=("auto", "ggui", "raster"), default="auto",
                   help="frame renderer (default: GGUI where Vulkan works, else raster)")
    p.add_argument("--frame-every", type=non_negative, metavar="DT", help="simulated seconds between frames")
    p.add_argument("--checkpoint-every", type=non_negative, metavar="DT",
                   help="simulated seconds between checkpoints")
    p.add_argument("--resume", metavar="DIR_OR_FILE", help="continue from a run folder's latest checkpoint")
    p.add_argument("--resume-anyway", action="store_true",
                   help="resume even if the scene or options differ from the checkpoint's (recorded in summary.json)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in the output folder")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


class Crash(Exception):
    """An unexpected failure whose traceback was written to ``path``."""

    def __init__(self, exc, path):
        super().__init__(f"{type(exc).__name__}: {exc}")
        self.path = path


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def cmd_run(argv):
    args = run_parser().parse_args(argv)
    from .. import backend
    from ..render import make_renderer
    from ..scene.schema import load_scene
    from .runner import Runner

    path = resolve_scene(args.scene)
    scene = load_scene(path, args.overrides)
    if args.end_time is not None:
        scene.run.end_time = args.end_time
    if args.out is not None and not args.out.strip():
        raise UsageError('--out "": expected a folder (leave --out out for renders/<scene>)')
    out = args.out or os.path.join("renders", scene.name)
    if args.resume and not args.out and os.path.isdir(args.resume):
        out = args.resume
    if args.frame_every is not None:
        scene.render.frame_interval = args.frame_every
    backend.init(arch=args.arch, precision=args.precision, quiet=args.quiet)
    factory = None if args.no_render else (lambda cap: make_renderer(scene, out, args.renderer, cap))
    runner = Runner(scene, out, renderer_factory=factory, resume=args.resume, resume_anyway=args.resume_anyway,
                    overwrite=args.overwrite, quiet=args.quiet, frame_every=args.frame_every,
                    checkpoint_every=args.checkpoint_every)
    try:
        summary = runner.execute()
    except Exception as exc:
        raise Crash(exc, _write_traceback(out)) from None
    _auto_plot(out, args.quiet)
    if not args.quiet or summary["status"] not in ("completed",):
        _report(summary, out)
    return summary["exit_status"]


def _write_traceback(folder):
    """The current exception's traceback, written into ``folder`` (or a temporary file)."""
    text = traceback.format_exc()
    for where in ([folder] if folder and os.path.isdir(folder) else []) + [tempfile.gettempdir()]:
        try:
            path = os.path.join(where, f"traceback-{os.getpid()}.txt")
            with open(path, "w") as fh:
                fh.write(text)
            return path
        except OSError:
            continue
    return None


def _auto_plot(out, quiet):
    """Plot the probes when matplotlib (the [plot] extra) is installed; skip otherwise."""
    from ..render.plots import PlotsUnavailable, plot_run

    try:
        plot_run(out)
    except PlotsUnavailable:
        if not quiet:
            print("note: pip install 'taichi_mps[plot]' to plot the probes automatically", file=sys.stderr)
    except OSError as exc:
        # the run's own outputs and its exit status stand; the plots can be made later
        print(f"warning: the probe plots could not be written ({exc.strerror or exc}); "
              f"'python -m taichi_mps plot {out}' makes them", file=sys.stderr)


def _report(summary, out):
    s = summary
    line = (f"{s['scene']}: {s['status']} at t = {s['simulated_time']:.6g} s after {s['steps']} steps, "
            f"{s['wall_time_s']:.1f} s wall, {s['particle_steps_per_s'] / 1e3:.0f}k particle-steps/s, "
            f"CG {s['cg_iterations']['mean']:.1f} it/step (max {s['cg_iterations']['max']}), "
            f"{s['removed_particles']} removed; outputs in {out}")
    print(line, file=sys.stderr)
    e = s.get("energy") or {}
    if e.get("max_growth") is not None:
        scale = (e.get("scale_is") or "the energy it can release").split(" (")[0]
        print(f"energy: E - E0 peaked at {100 * e['max_growth']:+.2f}% of {scale} "
              f"(t = {e['t_max_growth']:.3g} s); fastest particle {e['max_speed_ratio']:.2f} sqrt(2 g H)",
              file=sys.stderr)
    if s["warnings"]:
        print(f"{len(s['warnings'])} warning(s), also in summary.json:", file=sys.stderr)
        for w in s["warnings"]:
            print(f"  - {w}", file=sys.stderr)
    if s["status"] == "diverged":
        saved = "probes.csv, summary.json" + (", frames and video so far" if s.get("frames") else "")
        print(f"\nThe run diverged: {s['reason']}.\nEverything up to the last good state is saved in "
              f"{out} ({saved}); the last good checkpoint is {s.get('last_checkpoint')}.", file=sys.stderr)
    if s["status"] == "failed":
        print(f"\nThe run failed: {s['reason']}.", file=sys.stderr)
    if s["status"] == "interrupted":
        print(f"{s['reason']}; resume with: python -m taichi_mps {s['scene_file']} --resume {out}",
              file=sys.stderr)


def main(argv=None):
    """Run the command line; returns the exit status (never raises, never prints a raw
    traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    old = {}
    if threading_main():
        # SIGINT too, explicitly: one started in the background by a shell inherits it ignored
        for name in ("SIGINT", "SIGTERM", "SIGHUP"):
            if hasattr(signal, name):
                old[name] = signal.signal(getattr(signal, name), _raise_interrupted)
    try:
        return _dispatch(argv)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"error: cannot access{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _exit_now("interrupted before the run started; nothing was written", 128 + signal.SIGINT)
    except Interrupted as exc:
        return _exit_now(f"stopped by {exc} before the run started; nothing was written", 128 + exc.signum)
    except Crash as exc:
        print(f"error: internal failure ({exc}); the full traceback is in {exc.path}; please report it",
              file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: say so in one paragraph, keep the traceback in a file
        path = _write_traceback(None)
        print(f"error: internal failure ({type(exc).__name__}: {exc}); the full traceback is in {path}; "
              f"please report it", file=sys.stderr)
        return 1
    finally:
        for name, h in old.items():
            signal.signal(getattr(signal, name), h)


def _exit_now(message, code):
    """Leave at once: an interrupt during imports or Taichi's start-up can leave a half-made
    runtime whose shutdown hooks would be interrupted again (and exit by the signal)."""
    print(message, file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(code)


def threading_main():
    import threading

    return threading.current_thread() is threading.main_thread()


def _dispatch(argv):
    if argv and argv[0] in SUBCOMMANDS:
        cmd, rest = argv[0], argv[1:]
    else:
        cmd, rest = "run", argv
    if cmd == "run":
        return cmd_run(rest)
    if cmd == "bench":
        from . import bench

        return bench.main(rest)
    if cmd == "validate":
        from . import validate_cmd

        return validate_cmd.main(rest)
    if cmd == "sweep":
        from . import sweep

        return sweep.main(rest)
    from .render_cmd import COMMANDS

    return COMMANDS[cmd](rest)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
