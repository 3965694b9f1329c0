"""``mjsoft benchmark``: MFI and APF on drawn scenes (paired seeds), success with its interval, failure
classes, a plot and stills of a few failures (docs/benchmark.md)."""

from __future__ import annotations

import argparse
import collections
import dataclasses
import pathlib
import sys

from mjsoft import benchmark, episode, record, scenes, sweep, tasks
from mjsoft.cli import argtypes
from mjsoft.errors import MjsoftError


def controllers(text: str) -> tuple[str, ...]:
    """A comma-separated list of controllers, e.g. ``mfi,apf``."""
    names = tuple(dict.fromkeys(c.strip() for c in text.split(",") if c.strip()))
    bad = [c for c in names if c not in episode.CONTROLLERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"must be a comma-separated list of {', '.join(episode.CONTROLLERS)}, "
                                         f"got {text!r}")
    return names


def family(text: str):
    """A family name of :data:`mjsoft.scenes.FAMILIES`, or a folder of task files."""
    if text in scenes.FAMILIES:
        return text
    if pathlib.Path(text).is_dir():
        return scenes.family_from_folder(text)
    raise MjsoftError(f"must be one of {', '.join(scenes.FAMILIES)} or a folder of task files; got {text!r}",
                      key="family")


def _jobs(args, families, out) -> list[benchmark.SceneJob]:
    bases = ("fixed", "planar") if args.base == "both" else (args.base,)
    jobs = []
    for fam in families:
        for base in (("file",) if isinstance(fam, scenes.Folder) else bases):
            name = fam.name if isinstance(fam, scenes.Folder) else fam
            label = name if len(bases) == 1 or base == "file" else f"{name}-{base}"
            jobs += [benchmark.SceneJob(fam, seed, "fixed" if base == "file" else base, args.plant, args.controllers,
                                        label, out, duration=args.duration)
                     for seed in range(args.first_seed, args.first_seed + args.seeds)]
    return jobs


def _skipped(results, jobs) -> dict:
    """One line per family whose draws could not run (a family another part has not wired yet, an
    infeasible file): {label: reason}."""
    out: dict = {}
    for r in (r[0] for r in results if r and "error" in r[0]):
        out.setdefault(r["family"], []).append(r["error"])
    total = collections.Counter(j.label for j in jobs)
    for label, errors in out.items():
        print(f"{label}: {len(errors)} of {total[label]} draws skipped: {errors[0]}")
    return {label: errors[0] for label, errors in out.items()}


def _stills(eps, stem: pathlib.Path, jobs, n: int, opts: dict) -> None:
    """Re-run the first failure of each family and controller (up to ``n``; the runs are deterministic)
    with the full log, and render each one's last frame."""
    from mjsoft import render

    first: dict = {}
    for e in eps:
        if benchmark.classify(e) is not None:
            first.setdefault((e["family"], e["controller"]), e)
    picked = list(first.values())[:n]
    if not picked:
        return
    if not render.gl_available():
        print("stills: skipped (no OpenGL context for rendering; see mjsoft/gl.py)")
        return
    folder = stem.parent / f"{stem.name}_stills"
    by_key = {(j.label, j.seed): j for j in jobs}
    again = [dataclasses.replace(by_key[e["family"], e["seed"]], controllers=(e["controller"],), out=str(folder),
                                 log="full") for e in picked]
    if opts["executor"] == "ray" and opts["workers"] is None:
        opts = {**opts, "workers": "auto"}
    reruns = sweep.run_sweep(again, benchmark.run_scene, desc="stills", **{**opts, "executor": "process",
                                                                          "address": None})
    for e, (r,) in zip(picked, reruns):
        png = pathlib.Path(r["record"]).with_suffix(".png")
        try:
            render.still(r["record"], png)
        except MjsoftError as err:
            print(f"still: skipped ({err})")
            return
        print(f"still: {png}  ({e['family']} {e['controller'].upper()} seed {e['seed']}: {benchmark.classify(e)})")


def benchmark_cmd(args) -> int:
    families = [family(f) for f in args.families or scenes.FAMILIES]
    opts = argtypes.sweep_options(args)
    stem = pathlib.Path(args.json) if args.json else \
        pathlib.Path("renders") / record.default_name("benchmark") / "benchmark.json"
    argtypes.check_output_file(stem, "--json", (".json",))
    if args.out:
        argtypes.check_output_file(pathlib.Path(args.out) / "x", "--out")
    jobs = _jobs(args, families, args.out)
    interrupted = None
    try:
        results = sweep.run_sweep(jobs, benchmark.run_scene, desc="benchmark", **opts)
    except sweep.SweepInterrupted as stop:
        results, interrupted = stop.results, stop.signal
    skipped = _skipped(results, jobs)
    eps = [e for r in results for e in r if "error" not in e]
    rows = benchmark.aggregate(eps)
    print(benchmark.format_table(rows) if rows else "no episode ran")
    about = {"command": " ".join(sys.argv), "seeds": args.seeds, "first_seed": args.first_seed, "base": args.base,
             "plant": args.plant,
             "duration_s": args.duration, "controllers": list(args.controllers), "skipped": skipped}
    print(f"json: {benchmark.write_json(rows, stem, **about, **({'interrupted': interrupted} if interrupted else {}))}")
    if rows:
        print(f"plot: {', '.join(str(p) for p in benchmark.plot(rows, stem.with_suffix('')))}")
    if interrupted:
        print(f"interrupted ({interrupted}): {len(results)} of {len(jobs)} scenes finished")
        return 130
    if args.stills > 0:
        try:
            _stills(eps, stem.with_suffix(""), jobs, args.stills, opts)
        except sweep.SweepInterrupted as stop:
            print(f"stills: interrupted ({stop.signal})")
            return 130
    return 0


def register(sub) -> None:
    p = sub.add_parser("benchmark", help="MFI and APF on drawn scene families: success, failures, plot")
    p.add_argument("families", nargs="*", metavar="FAMILY|FOLDER",
                   help=f"{', '.join(scenes.FAMILIES)} or a folder of task files (default: every family)")
    p.add_argument("--seeds", type=argtypes.positive_int, default=20, help="scenes per family (default 20)")
    p.add_argument("--first-seed", type=argtypes.seed, default=0, help="the first seed (default 0)")
    p.add_argument("--controllers", type=controllers, default=episode.CONTROLLERS, help="default mfi,apf")
    p.add_argument("--plant", choices=tasks.PLANTS, default=None, help="default the draws' (kinematic)")
    p.add_argument("--duration", type=argtypes.positive_float, default=None, metavar="S",
                   help="episode length, s (default the draws' 60 s)")
    p.add_argument("--base", choices=("fixed", "planar", "both"), default="fixed", help="drawn families' base")
    p.add_argument("--json", default=None, metavar="FILE", help="the table as JSON; the plot (.png, .svg) and "
                   "the stills go beside it (default renders/benchmark-<time>/benchmark.json)")
    p.add_argument("--out", default=None, metavar="DIR", help="a summary record of every episode (default none)")
    p.add_argument("--stills", type=int, default=3, metavar="N",
                   help="re-run and render the last frame of up to N failures (default 3; 0: none)")
    argtypes.add_sweep_arguments(p)
    p.set_defaults(func=benchmark_cmd)
