"""Command line: ``python -m taichi_mps [SCENE] [options]`` runs a scene.

Subcommands: ``run`` (the default), ``render``, ``plot``, ``bench``, ``validate``.  Every
expected failure is a :class:`~taichi_mps.errors.InputError`, caught here once: one
message, exit status 2, never a traceback.  Exit status: 0 completed, 2 bad input, 3 the
run diverged, 130 interrupted (Ctrl-C).
"""
import os
import sys

from ..errors import InputError
from ..scene.catalog import DEFAULT_SCENE, resolve_scene
from .args import Parser, backend_args, non_negative, positive

SUBCOMMANDS = ("run", "render", "plot", "bench", "validate")


def run_parser():
    p = Parser(prog="python -m taichi_mps", description="Run an MPS scene.")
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
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in the output folder")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def cmd_run(argv):
    args = run_parser().parse_args(argv)
    from .. import backend
    from ..render import make_renderer
    from ..scene.schema import load_scene
    from .runner import STATUS_EXIT, Runner

    path = resolve_scene(args.scene)
    scene = load_scene(path, args.overrides)
    if args.end_time is not None:
        scene.run.end_time = args.end_time
    out = args.out or os.path.join("renders", scene.name)
    if args.resume and not args.out and os.path.isdir(args.resume):
        out = args.resume
    backend.init(arch=args.arch, precision=args.precision)
    runner = Runner(scene, out, resume=args.resume, overwrite=args.overwrite,
                    quiet=args.quiet, frame_every=args.frame_every, checkpoint_every=args.checkpoint_every)
    if not args.no_render:
        if args.frame_every is not None:
            scene.render.frame_interval = args.frame_every
        runner.renderer = make_renderer(scene, out, args.renderer, runner.sim.state.capacity)
    summary = runner.execute()
    _auto_plot(out, args.quiet)
    if not args.quiet or summary["status"] != "completed":
        _report(summary, out)
    return STATUS_EXIT.get(summary["status"], 1)


def _auto_plot(out, quiet):
    """Plot the probes when matplotlib (the [plot] extra) is installed; skip otherwise."""
    from ..render.plots import PlotsUnavailable, plot_run

    try:
        plot_run(out)
    except PlotsUnavailable:
        if not quiet:
            print("note: pip install 'taichi_mps[plot]' to plot the probes automatically", file=sys.stderr)


def _report(summary, out):
    s = summary
    line = (f"{s['scene']}: {s['status']} at t = {s['simulated_time']:.6g} s after {s['steps']} steps, "
            f"{s['wall_time_s']:.1f} s wall, {s['particle_steps_per_s'] / 1e3:.0f}k particle-steps/s, "
            f"CG {s['cg_iterations']['mean']:.1f} it/step (max {s['cg_iterations']['max']}), "
            f"{s['removed_particles']} removed; outputs in {out}")
    print(line, file=sys.stderr)
    if s["status"] == "diverged":
        print(f"\nThe run diverged: {s['reason']}.\nEverything up to the last good state is saved in "
              f"{out} (probes.csv, summary.json, frames and video so far); the last good checkpoint is "
              f"{s.get('last_checkpoint')}.", file=sys.stderr)
    if s["status"] == "interrupted":
        print(f"resume with: python -m taichi_mps {s['scene_file']} --resume {out}", file=sys.stderr)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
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
        from .render_cmd import COMMANDS

        return COMMANDS[cmd](rest)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
