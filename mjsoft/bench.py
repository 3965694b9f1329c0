"""``mjsoft bench kinematics|model|episode``: speed figures printed by a command, never asserted in tests.

Ratios are measured in one run, on the same machine, back to back.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from mjsoft import argtypes

# Each target: the module and function that prints its table and returns an exit code.
_TARGETS = {
    "kinematics": "mjsoft.bench:bench_kinematics",
    "model": "mjsoft.validate:bench_model",
    "episode": "mjsoft.episode:bench_episode",
}


def _per_call(fn, repeats: int) -> float:
    """Best-of-5 mean seconds per call of ``fn()``."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def bench_kinematics(args) -> int:
    """Tip transform + analytic Jacobian vs the paper's forward-difference Jacobian (sim3)."""
    from mjsoft import kinematics as K
    from mjsoft.arm import load_arm

    arm = load_arm(getattr(args, "arm", None) or "sim3")
    rng = np.random.default_rng(0)
    qs = rng.uniform(arm.q_min, arm.q_max, size=(64, arm.n_chambers))
    state = {"i": 0}

    def analytic():
        q = qs[state["i"] % 64]
        state["i"] += 1
        return K.points_and_jacobians(arm, q, tip, angular=True)

    def finite_difference():
        q = qs[state["i"] % 64]
        state["i"] += 1
        return K.point_transform(arm, q), K.point_jacobian_fd(arm, q)

    tip = [(arm.n_segments, 1.0)]
    body = tip + K.active_points(arm, 3)

    def controller_points():
        q = qs[state["i"] % 64]
        state["i"] += 1
        return K.points_and_jacobians(arm, q, body)

    n = 300 if getattr(args, "quick", False) else 2000
    t_an = _per_call(analytic, n)
    t_fd = _per_call(finite_difference, max(n // 4, 50))
    t_body = _per_call(controller_points, n)
    err = max(np.abs(K.points_and_jacobians(arm, q, tip)[1][0] - K.point_jacobian_fd(arm, q)).max() for q in qs[:8])
    print(f"mjsoft bench kinematics  arm={arm.name}  (numpy, one core, best of 5)")
    print(f"  tip transform + analytic Jacobian        {t_an * 1e6:8.1f} us/call   (target <= 30 us)")
    print(f"  tip transform + forward-difference J     {t_fd * 1e6:8.1f} us/call")
    print(f"  speed-up analytic vs finite difference   {t_fd / t_an:8.1f} x      (target >= 5 x)")
    print(f"  tip + {len(body) - 1} active points, all Jacobians   {t_body * 1e6:8.1f} us/call   (controller step)")
    print(f"  forward-difference Jacobian error        {err:8.1e} (max abs, delta = 1e-6 m)")
    return 0


def _run(args) -> int:
    module, func = _TARGETS[args.target].split(":")
    return int(getattr(importlib.import_module(module), func)(args) or 0)


def add_cli(sub) -> None:
    p = sub.add_parser("bench", help="print speed figures (kinematics, model, episode)")
    p.add_argument("target", choices=sorted(_TARGETS))
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    p.add_argument("--arm", default=None, help="arm for the kinematics benchmark (default sim3)")
    p.add_argument("--links", type=argtypes.links_per_segment, default=None,
                   help="episode: links per segment of the dynamic plants (default the model's)")
    p.set_defaults(func=_run)
