"""The shared pipeline: no guarded pressure above the ceiling or a step above the slew limit,
whatever the input; and the same property on the wire, through pyserial and a pty."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mjsoft.backends import protocol as P
from mjsoft.backends.pipeline import CommandPipeline, InvalidCommand, guard
from mjsoft.pressure_map import PressureMap

N = 6
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(any_float, st.floats(-1e6, 1e6), st.floats(-0.05, 0.05), st.sampled_from([0.0, 1e300, -1e300]))
command = st.one_of(st.lists(wild, min_size=N, max_size=N), st.lists(wild, min_size=0, max_size=9))
fast = settings(max_examples=150, deadline=None)


def _check_stream(frames, p_max, max_step):
    prev = np.zeros(N)
    step = math.floor(max_step)
    for p in frames:
        p = np.asarray(p, dtype=float)
        assert np.all(p >= 0) and np.all(p <= p_max), p
        assert np.all(np.abs(p - prev) <= step), (p, prev)
        assert np.all(p == np.rint(p))
        prev = p


@fast
@given(st.lists(command, min_size=1, max_size=25), st.floats(1e3, 1e8), st.floats(0.001, 0.1))
def test_guarded_stream_respects_ceiling_and_slew(arm, cmds, slew_rate, dt):
    pipe = CommandPipeline(arm, dt=dt, slew_rate=slew_rate)
    frames = []
    for q in cmds:
        try:
            frames.append(pipe(q).p_guarded)
        except InvalidCommand:
            assert len(q) != N or not all(math.isfinite(v) for v in q)
    _check_stream(frames, arm.pressure_max, pipe.max_step)


@fast
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=N, max_size=N),
       st.lists(st.floats(0, 3e5), min_size=N, max_size=N), st.floats(1.0, 1e6))
def test_guard_alone_with_wild_targets(target, prev, max_step):
    prev = np.rint(np.array(prev))
    p, ceiling, floor, slew = guard(np.array(target), prev, p_max=3e5, max_step=max_step)
    assert np.all((p >= 0) & (p <= 3e5)) and np.all(np.abs(p - prev) <= math.floor(max_step))


@fast
@given(st.lists(wild, min_size=N, max_size=N))
def test_calibrated_style_map_with_offsets_is_guarded_too(arm, q):
    m = PressureMap("test", np.diag(np.linspace(1e7, 4e7, N)), np.linspace(-2e4, 5e4, N))
    pipe = CommandPipeline(arm, m, slew_rate=1e9)
    try:
        p = pipe(q).p_guarded
    except InvalidCommand:
        return
    assert np.all((p >= 0) & (p <= arm.pressure_max))


def test_invalid_commands_are_rejected_with_a_reason(arm):
    pipe = CommandPipeline(arm)
    for bad, word in [([0.0] * 5, "shape"), ([np.nan] + [0.0] * 5, "non-finite"),
                      ([np.inf] * 6, "non-finite"), (["a"] * 6, "numeric")]:
        with pytest.raises(InvalidCommand, match=word):
            pipe(bad)
    assert np.all(pipe.p_prev == 0)


def test_flags_report_what_the_guard_did(arm):
    pipe = CommandPipeline(arm, dt=0.02, slew_rate=1e6)     # 20 kPa per frame
    s = pipe([0.5, -0.5, 0.001, 0, 0, 0])
    assert s.length_clipped.tolist() == [True, True, False, False, False, False]
    assert s.slew[0] and not s.slew[2] and s.p_guarded[0] == 20000
    big = PressureMap("test", np.diag(np.full(N, 1e9)), np.zeros(N))
    s = CommandPipeline(arm, big, slew_rate=1e12)(arm.q_max)
    assert s.ceiling.all() and np.all(s.p_guarded == arm.pressure_max)


# --- the same property on the wire -------------------------------------------------------------
@pytest.fixture(scope="module")
def wire_rig():
    from mjsoft import load_arm
    from mjsoft.backends.fake_device import FakeRegulatorBoard, Faults
    from mjsoft.backends.pneumatic import PneumaticBackend
    arm = load_arm("proto2")
    # the board's own over-limit protection is switched off: only the host guard stands between
    board = FakeRegulatorBoard.on_pty(n_channels=N, p_max=arm.pressure_max,
                                      faults=Faults(accept_over_limit=True)).start()
    rig = PneumaticBackend(arm, board.port, ack_timeout=0.08, boot_timeout=1.0, dt=0.01, slew_rate=3e6)
    with rig:
        yield board, rig
    board.stop()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(command, min_size=1, max_size=12))
def test_no_frame_on_the_wire_exceeds_ceiling_or_slew(wire_rig, cmds):
    board, rig = wire_rig
    for q in cmds:
        try:
            rig.command(q)
        except InvalidCommand:
            pass
    frames = []
    for line in board.received():
        kind = P.frame_type(line)
        if kind == P.VENT:
            frames.append(np.zeros(N))
        elif kind == P.SET:
            f = P.parse(line)
            assert len(f.args) == N
            frames.append(P.from_wire(f.args))
    _check_stream(frames, rig.pipeline.p_max, rig.pipeline.max_step)
    assert np.all(board.setpoints() <= rig.pipeline.p_max)
