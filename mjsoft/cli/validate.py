"""``mjsoft validate``: the MuJoCo rod against the modal kinematics (table, JSON, plot)."""

from __future__ import annotations

import json

from mjsoft import plots, validate
from mjsoft.arm import load_arm
from mjsoft.cli import argtypes
from mjsoft.pressure_map import MAPS
from mjsoft.tasks import PLANTS


def _print_summary(r: dict) -> None:
    t, tp = r["tip_error_mm"], r["tip_error_pct_length"]
    b = r["body_error_mm"]
    extra = f" map={r['pressure_map']}" if "pressure_map" in r else ""
    print(f"{r['arm']} plant={r['plant']}{extra} gravity={'on' if r['gravity'] else 'off'} "
          f"samples={r['samples']} seed={r['seed']} links={r['links_per_segment']} dt={r['timestep'] * 1e3:g} ms")
    if r["gravity"]:   # the kinematics carries no load: what follows is the sag plus the model's error
        print("  gravity on: offsets from the gravity-free kinematics, the sag included, not model error; the "
              "model's error under gravity: mjsoft validate --reference cosserat")
    word = "tip offset" if r["gravity"] else "tip error "
    print(f"  {word}  mean {t['mean']:.3f}  p95 {t['p95']:.3f}  max {t['max']:.3f} mm   "
          f"({tp['mean']:.3f} / {tp['p95']:.3f} / {tp['max']:.3f} % of {r['arm_length_m'] * 1e3:.0f} mm)")
    print(f"  body points mean {b['mean']:.3f}  p95 {b['p95']:.3f}  max {b['max']:.3f} mm")
    for s in r["segment_end_error_mm"]:
        print(f"  segment {s['segment']} end mean {s['mean']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f} mm")
    if "map_clipped_samples" in r:
        u = r.get("tip_error_pct_length_unclipped")
        extra = (f"; without them tip p95 {r['tip_error_mm_unclipped']['p95']:.3f} mm ({u['p95']:.3f} %)"
                 if u else "")
        print(f"  map asked for p < 0 or p > pressure_max (clipped) in {r['map_clipped_samples']} of "
              f"{r['samples']} samples{extra}")
    c = r["chamber_length_error_mm"]
    print(f"  chamber length error mean {c['mean']:.3f}  p95 {c['p95']:.3f}  max {c['max']:.3f} mm")
    st = r["steady_time_s"]
    print(f"  steady-state time mean {st['mean']:.2f}  p95 {st['p95']:.2f}  max {st['max']:.2f} s "
          f"({r['steady_rule']}); unsettled {r['unsettled']}, diverged {r['diverged']}")
    if "sag" in r:
        s = r["sag"]
        print(f"  gravity sag: straight {s['straight_mm']:.3f} mm, half bend {s['bent_mm']:.3f} mm "
              f"(tip offset {s['bent_error_mm']:.3f} mm)")
    print(f"  wall time {r['wall_time_s']:.1f} s")


def reference_cmd(args) -> int:
    """``validate --reference cosserat``: the rod's statics, pressure bends and first mode against PyElastica."""
    from mjsoft import validate_cases

    arm = load_arm(args.arm)
    rows = validate_cases.compare_all(args.arm, links_per_segment=args.links)
    validate_cases.print_table(arm.name, rows)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"arm": arm.name, "reference": "cosserat", "cases": rows}, f, indent=1)
        print(f"  json: {args.json}")
    return 0


def validate_cmd(args) -> int:
    if args.reference == "cosserat":
        return reference_cmd(args)
    arm = load_arm(args.arm)
    r = validate.run_validation(arm, plant=args.plant, gravity=args.gravity == "on", samples=args.samples,
                                seed=args.seed, links_per_segment=args.links, pressure_map=args.pressure_map,
                                progress=True, keep_shapes=4 if args.plot else 0, **argtypes.sweep_options(args))
    _print_summary(r)
    if args.plot:
        plots.save(plots.plot_validation(r), args.plot, dpi=110)
        print(f"  plot: {args.plot}")
    if args.json:
        r.pop("shapes", None)
        with open(args.json, "w") as f:
            json.dump(r, f, indent=1)
        print(f"  json: {args.json}")
    if "interrupted" in r:
        print(f"  interrupted ({r['interrupted']}): {r['finished']} of {r['samples']} samples finished")
        return 130
    return 0


def register(sub) -> None:
    p = sub.add_parser("validate", help="compare the MuJoCo rod with the modal kinematics",
                       description=validate.__doc__.split("\n\n")[1])
    p.add_argument("--arm", default="sim3", help="sim3 | proto2 | path to an arm TOML (default sim3)")
    p.add_argument("--plant", default="length", choices=PLANTS, help="the plant (default length)")
    p.add_argument("--gravity", default="off", choices=("on", "off"))
    p.add_argument("--samples", type=argtypes.positive_int, default=50)
    p.add_argument("--seed", type=argtypes.seed, default=0)
    p.add_argument("--links", type=argtypes.links_per_segment, default=None, help="links per segment (at least 2)")
    p.add_argument("--pressure-map", default=None, choices=MAPS, help="default: the arm's actuation.pressure_map")
    p.add_argument("--json", default=None, metavar="FILE")
    p.add_argument("--plot", default=None, metavar="FILE", help="PNG")
    p.add_argument("--reference", default="kinematics", choices=("kinematics", "cosserat"),
                   help="kinematics: the modal kinematics (default); cosserat: a PyElastica Cosserat rod on the "
                   "hanging, tip-load, pressure and first-mode cases (pip install 'mjsoft[cosserat]')")
    argtypes.add_sweep_arguments(p)
    p.set_defaults(func=validate_cmd)
