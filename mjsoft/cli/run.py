"""``mjsoft run``, ``mjsoft compare``, ``mjsoft demo``: closed-loop episodes, their records and media."""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys
import tempfile

from mjsoft import episode, plots, record, render, tasks
from mjsoft.cli import argtypes
from mjsoft.cli.render import check_video_request, parse_size
from mjsoft.errors import MjsoftError


def _media(args, rec_a, rec_b=None):
    """Write the requested video (single or side by side)."""
    if not getattr(args, "video", None):
        return None
    size = parse_size(args.size)
    if rec_b is None:
        return render.render_record(rec_a, args.video, camera=args.camera, size=size, fps=args.fps)
    return render.render_side_by_side(rec_a, rec_b, args.video, labels=("MFI", "APF"), camera=args.camera,
                                      size=size, fps=args.fps)


def _check_outputs(args, video_logs: tuple[str | None, ...]) -> None:
    """Every output argument checked before anything is simulated (a bad one costs no run)."""
    if args.video:
        if args.log not in video_logs:
            raise MjsoftError(f"a video is made from a per-step log, which --log {args.log} does not keep",
                              key="--video")
        check_video_request(args.video, args.size, args.fps, args.camera)
    if args.json:
        argtypes.check_output_file(args.json, "--json")
    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise MjsoftError(f"{args.out!r} is a file, not a folder", key="--out")
    argtypes.check_output_file(out / "x", "--out")


@contextlib.contextmanager
def _outputs_after(kept):
    """Outputs written after a run: a file-system failure there is one line, and the record stays."""
    try:
        yield
    except OSError as err:
        raise MjsoftError(f"cannot write {err.filename or 'an output'} ({err.strerror}); the run's record "
                          f"is kept in {kept}") from None


def run(args) -> int:
    task = tasks.load_task(args.task)
    _check_outputs(args, ("full", "none"))
    with tempfile.TemporaryDirectory(prefix="mjsoft-run-") as scratch:
        # --log none with a video: the record the video is made from lives only until it is made.
        out, log = (scratch, "full") if args.video and args.log == "none" else (args.out, args.log)
        m, path = episode.run_episode(task, args.controller, seed=args.seed, plant=args.plant, out_dir=out,
                                      log=log, params={"command": " ".join(sys.argv)})
        print(episode.summary_line(m))
        if path is not None and out == args.out:
            print(f"record: {path}")
        with _outputs_after(path):
            if args.json:
                record.write_json(args.json, m)
            video = _media(args, path)
    if video:
        print(f"video: {video}")
    return 0


def compare(args) -> int:
    task = tasks.load_task(args.task)
    _check_outputs(args, (None, "full"))
    summary, folder = episode.compare(task, args.seeds, first_seed=args.first_seed, plant=args.plant,
                                      out_dir=args.out, log=args.log, **argtypes.sweep_options(args))
    if "interrupted" in summary:   # the finished episodes' table; no plot or video
        print(episode.format_table(summary) if summary["table"] else "no episode finished")
        if folder is not None:
            print(f"records: {folder}")
        return 130
    print(episode.format_table(summary))
    recs = {c: r for c, r in summary["records"].items() if pathlib.Path(r).is_dir()}   # (Ray: on this node)
    if len(recs) == 2:      # the first seed's full records: the plot and the video
        fig = plots.plot_comparison({"MFI": recs["mfi"], "APF": recs["apf"]},
                                    title=f"{task.name} ({summary['plant']} plant), seed {args.first_seed}")
        figs = plots.save(fig, folder / "comparison.png", folder / "comparison.svg")
        print(f"plots: {', '.join(str(f) for f in figs)}")
    with _outputs_after(folder):
        if args.json:
            record.write_json(args.json, summary)
        video = _media(args, recs["mfi"], recs["apf"]) if len(recs) == 2 else None
    if video:
        print(f"video: {video}")
    if folder is not None:
        print(f"records: {folder}")
    return 0


def demo(args) -> int:
    """The README's main job: scene (a), MFI against APF, table + Fig. 4-style plot + side-by-side video."""
    out = pathlib.Path(args.out)
    ns = argparse.Namespace(task="plane", seeds=args.seeds, first_seed=0, plant=None, out=str(out), workers=None,
                            executor="process", address=None,
                            json=str(out / "demo.json"), log=None, video=str(out / "demo_plane_mfi_vs_apf.mp4"),
                            camera="front", size="480x360", fps=15)
    return compare(ns)


def _common(p) -> None:
    p.add_argument("task", help=f"shipped task ({', '.join(tasks.available_tasks())}) or a task TOML file")
    p.add_argument("--plant", choices=tasks.PLANTS, default=None, help="override the task's plant")
    p.add_argument("--out", default="renders", help="folder for the run record(s) (default renders/)")
    p.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    p.add_argument("--video", default=None, help="write a video (.mp4 or .gif) of the run")
    p.add_argument("--camera", default="front", help="camera name (front, side, top)")
    p.add_argument("--size", default="480x360", help="frame size WxH (default 480x360)")
    p.add_argument("--fps", type=float, default=15.0, help="video frame rate (default 15)")


def register(sub) -> None:
    levels = ", ".join(episode.LOG_LEVELS)
    p = sub.add_parser("run", help="one closed-loop episode of a task")
    _common(p)
    p.add_argument("--controller", choices=episode.CONTROLLERS, default="mfi")
    p.add_argument("--seed", type=argtypes.seed, default=0, help="episode seed, 0 to 2**31 - 1 (default 0)")
    p.add_argument("--log", choices=episode.LOG_LEVELS, default="full",
                   help=f"what the record keeps ({levels}): full = per-step log and model (re-renders), summary "
                   "= metrics, task and parameters, none = no record (default full)")
    p.set_defaults(func=run)
    p = sub.add_parser("compare", help="MFI and APF on the same seeds: table, plots, video")
    _common(p)
    p.add_argument("--seeds", type=argtypes.positive_int, default=20, help="number of seeds (default 20)")
    p.add_argument("--first-seed", type=argtypes.seed, default=0, help="the first seed (default 0)")
    p.add_argument("--log", choices=episode.LOG_LEVELS, default=None,
                   help=f"what each record keeps ({levels}); default full for the first seed (the plot and "
                   "video are made from it), summary for the others")
    argtypes.add_sweep_arguments(p)
    p.set_defaults(func=compare)
    p = sub.add_parser("demo", help="scene (a): MFI vs APF table, Fig. 4-style plot and side-by-side video")
    p.add_argument("--seeds", type=argtypes.positive_int, default=5)
    p.add_argument("--out", default="renders/demo")
    p.set_defaults(func=demo)
