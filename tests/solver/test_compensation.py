"""Compensation strategies against independent computations (numpy least squares, the naive
chain of test_kinematics, closed-form singularities)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solver.compensation import _snap_holds, compensate_points, make_settings
from solver.kinematics import Kinematics
from solver.machine import Machine, machine_from_dict
from solver.relevance import make_process, to_feature_frame
from solver.transforms import inverse, twist_from_transform
from tests.solver.conftest import demo_dict, random_commands, random_machine_dict
from tests.solver.test_kinematics import _naive_pose

FACE = make_process("face_milling")
ALL = make_process("all")


def _path(n: int, b0: float = 20.0) -> np.ndarray:
    """A smooth five-axis path on the demo machine (X, Y, Z, B, C in mm / deg)."""
    t = np.linspace(0.0, 1.0, n)
    return np.stack(
        [100 + 50 * np.sin(3 * t), 200 * t - 50, -200 - 20 * t, b0 + 10 * np.sin(2 * t),
         30 + 40 * t], axis=1,
    )  # fmt: skip


def _relevant_residual_naive(m: Machine, commands: np.ndarray, correction: np.ndarray,
                             proc_mask: np.ndarray) -> np.ndarray:
    """Relevant residual (tool frame) from the literal chain of kinematics.md."""
    out = np.zeros((len(commands), 6))
    for i in range(len(commands)):
        T_nom = _naive_pose(m, commands[i], False)
        T_act = _naive_pose(m, commands[i] + correction[i], True)
        out[i] = twist_from_transform(np.linalg.inv(T_nom) @ T_act)
    return out * proc_mask


@pytest.mark.parametrize("backend", ["clarabel", "highs"])
def test_optimized_cancels_relevant_error_on_the_nonlinear_model(backend: str) -> None:
    m = machine_from_dict(demo_dict())
    cmd = _path(60)
    out = compensate_points(m, cmd, [FACE], np.zeros(60, int), "optimized",
                            make_settings(m, backend=backend, idle_axes="free"))
    assert not out.flags["uncompensable"].any()
    res = _relevant_residual_naive(m, cmd, out.correction, FACE.mask())
    assert np.max(np.abs(res[:, :3])) < 1e-6 and np.max(np.abs(res[:, 3:])) < 1e-9
    # the error was there to begin with
    assert np.max(np.abs(out.error_f[:, 2])) > 1e-3


def test_zero_errors_give_zero_corrections() -> None:
    d = demo_dict()
    d["errors"] = {}
    m = machine_from_dict(d)
    out = compensate_points(m, _path(40), [FACE], np.zeros(40, int))
    assert np.all(out.correction == 0.0)
    assert not any(v.any() for v in out.flags.values())


def test_singular_b_zero_flags_eav_and_cancels_the_rest() -> None:
    """EA0Z (a tilt of the Z slide about x) gives EAV; at B = 0 on wCBXbZYt no small command
    produces a rotation about the tool x axis, so EAV stays, while EZV and EBV are cancelled."""
    d = demo_dict()
    d["errors"] = {"EA0Z": 3e-5, "EB0Z": -2e-5, "EZX": {"positions": [-400, 400],
                                                         "values": [0.0, 0.004]}}
    m = machine_from_dict(d)
    cmd = _path(30)
    cmd[:, 3] = 0.0  # B = 0 everywhere
    out = compensate_points(m, cmd, [FACE], np.zeros(30, int), "optimized",
                            make_settings(m, idle_axes="free"))
    assert out.flags["uncompensable"].all()
    assert np.all(out.cause == 1)  # singular
    np.testing.assert_allclose(out.residual_f[:, 3], out.error_f[:, 3], rtol=1e-3)
    assert np.max(np.abs(out.residual_f[:, 2])) < 1e-6  # EZV cancelled
    assert np.max(np.abs(out.residual_f[:, 4])) < 1e-9  # EBV cancelled
    # away from B = 0 the same errors are fully cancelled
    cmd[:, 3] = 15.0
    out2 = compensate_points(m, cmd, [FACE], np.zeros(30, int), "optimized",
                             make_settings(m, idle_axes="free"))
    assert not out2.flags["uncompensable"].any()


def test_optimized_one_norm_never_exceeds_minimum_two_norm_solution() -> None:
    """Where nothing binds, the weighted 1-norm optimum is no worse than pinv of the same
    (linearized, filtered) equations computed here independently."""
    rng = np.random.default_rng(7)
    m = machine_from_dict(random_machine_dict(rng, "wCBXbZYt"))
    cmd = random_commands(rng, m, 80)
    cmd[:, 3] = rng.uniform(10, 80, 80)  # away from the pole
    flank = make_process("flank_milling", cone_axis=[0.2, -0.5, 0.8])
    st_ = make_settings(m, direction_constraints=False)
    out = compensate_points(m, cmd, [flank], np.zeros(80, int), "optimized", st_)
    assert not out.flags["uncompensable"].any()
    k = Kinematics(m)
    q = k.to_internal(cmd)
    w = st_.weights
    T = k.nominal_pose(q)
    from solver.relevance import feature_frames

    R = feature_frames(flank, T[:, :3, :3])
    rows = list(flank.relevant)
    A = to_feature_frame(R, k.jacobian(q))[:, rows]
    t, _ = k.error_twist(q)
    b = -to_feature_frame(R, t)[:, rows]
    pinv_sol = np.einsum("nij,nj->ni", np.linalg.pinv(A), b)
    opt = out.correction * m.to_internal()
    l1_opt = np.sum(np.abs(opt) * w, axis=1)
    l1_pinv = np.sum(np.abs(pinv_sol) * w, axis=1)
    # the optimum is for the nonlinear model; allow the tiny linearization difference
    assert np.all(l1_opt <= l1_pinv * (1 + 1e-6) + 1e-12)
    assert np.mean(l1_opt) < np.mean(l1_pinv)  # tilted frames: the 1-norm choice matters


def test_regular_equals_independent_least_squares() -> None:
    m = machine_from_dict(demo_dict())
    cmd = _path(20)
    out = compensate_points(m, cmd, [ALL], np.zeros(20, int), "regular")
    k = Kinematics(m)
    q = k.to_internal(cmd)
    st_ = make_settings(m)
    S = np.array([1, 1, 1, 100.0, 100.0, 100.0])
    delta = np.zeros_like(q)
    for _ in range(6):  # Gauss-Newton on the full model, scipy-free reference
        T_act, _ = k.actual_pose(q + delta)
        r = twist_from_transform(inverse(k.nominal_pose(q)) @ T_act)
        J = k.jacobian(q + delta)
        for i in range(len(q)):
            As = (J[i] * S[:, None]) / st_.weights[None, :]
            y, *_ = np.linalg.lstsq(As, -(r[i] * S), rcond=None)
            delta[i] += y / st_.weights
    np.testing.assert_allclose(out.correction * m.to_internal(), delta, atol=1e-10)
    # a 5-axis machine cannot control the rotation about the tool axis: ECV stays
    assert np.all(np.abs(out.residual[:, 5]) > 1e-7)
    assert out.flags["uncompensable"].all()


def test_direction_constraints_hold_on_a_reversing_path() -> None:
    m = machine_from_dict(demo_dict())
    n = 200
    t = np.linspace(0, 1, n)
    cmd = _path(n)
    cmd[:, 0] = 100 + 0.02 * np.sin(40 * t)  # tiny reversing X steps, errors push across
    cmd[:, 2] = -200.0  # Z idle
    for policy in ("monotone", "hold", "free"):
        out = compensate_points(m, cmd, [FACE], np.zeros(n, int), "optimized",
                                make_settings(m, idle_axes=policy))
        comp = cmd + out.correction
        nominal_step = np.diff(cmd, axis=0)
        comp_step = np.diff(comp, axis=0)
        moving = np.abs(nominal_step) > 1e-12
        assert np.all(comp_step[moving] * np.sign(nominal_step[moving]) >= -1e-7)
        if policy == "hold":
            assert np.max(np.abs(comp_step[:, 2])) < 1e-9
        if policy != "free":
            idle_z = comp_step[:, 2]
            assert np.all(idle_z >= -1e-7) or np.all(idle_z <= 1e-7)


def test_max_correction_binds_and_flags_constrained() -> None:
    d = demo_dict()
    d["errors"] = {"EZ0Z": 0.5}
    m = machine_from_dict(d)
    out = compensate_points(m, _path(10), [FACE], np.zeros(10, int), "optimized",
                            make_settings(m, max_correction={"Z": 0.1}, idle_axes="free"))
    assert out.flags["uncompensable"].all() and np.all(out.cause == 2)
    assert np.max(np.abs(out.correction[:, 2])) <= 0.1 + 1e-12


def test_ratio_grows_towards_the_pole() -> None:
    m = machine_from_dict(demo_dict())
    bs = np.array([60.0, 30.0, 10.0, 3.0, 1.0])
    cmd = np.tile([100.0, 200.0, -200.0, 0.0, 30.0], (len(bs), 1))
    cmd[:, 3] = bs
    # the ratio a full cancellation needs: no compensability floor (threshold out of reach)
    out = compensate_points(m, cmd, [FACE], np.zeros(len(bs), int), "optimized",
                            make_settings(m, direction_constraints=False, ratio_threshold=1e12,
                                          max_correction={"B": 90, "C": 90}))
    assert np.all(np.diff(out.ratio_angular) > 0)
    assert out.ratio_angular[-1] > 20 and out.ratio_angular[0] < 20


def test_near_the_pole_is_flagged_not_forced() -> None:
    # face milling at B = 1 deg: cancelling EAV needs dC = EAV / sin B (57 x); with the default
    # threshold 20 the point is singular: EAV is left, EZV and EBV are still cancelled
    m = machine_from_dict(demo_dict())
    bs = np.array([30.0, 10.0, 1.0, -1.0])
    cmd = np.tile([100.0, 200.0, -200.0, 0.0, 30.0], (len(bs), 1))
    cmd[:, 3] = bs
    s = make_settings(m, direction_constraints=False, max_correction={"B": 90, "C": 90})
    out = compensate_points(m, cmd, [FACE], np.zeros(len(bs), int), "optimized", s)
    assert list(out.cause) == [0, 0, 1, 1]
    near = slice(2, 4)
    np.testing.assert_allclose(out.residual_f[near, 3], out.error_f[near, 3], rtol=1e-3)
    assert np.all(np.abs(out.residual_f[near, 2]) < 1e-6)
    assert np.all(np.abs(out.residual_f[near, 4]) < 1e-9)
    # what it does spend stays within the threshold's ratio
    assert np.all(out.ratio_angular[near] < 20)
    forced = compensate_points(
        m, cmd, [FACE], np.zeros(len(bs), int), "optimized",
        make_settings(m, direction_constraints=False, ratio_threshold=1e12,
                      max_correction={"B": 90, "C": 90}),
    )  # fmt: skip
    assert np.all(forced.cause == 0)
    assert np.all(np.abs(forced.correction[near, 4]) > 10 * np.abs(out.correction[near, 4]))
    np.testing.assert_allclose(out.correction[:2], forced.correction[:2], atol=1e-9)


TOPOS = ["wCBXbZYt", "wCAYbXZt", "wbXYZCBt", "wAbXYZBt"]


@given(seed=st.integers(0, 10_000), topo=st.sampled_from(TOPOS))
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_property_relevant_residual_below_tolerance(seed: int, topo: str) -> None:
    rng = np.random.default_rng(seed)
    m = machine_from_dict(random_machine_dict(rng, topo))
    cmd = random_commands(rng, m, 12)
    rot_cols = [i for i, a in enumerate(m.axis_names) if a in "ABC"]
    cmd[:, rot_cols[0]] = rng.uniform(15, 75, 12) * rng.choice([-1, 1], 12)
    out = compensate_points(m, cmd, [FACE], np.zeros(12, int), "optimized",
                            make_settings(m, direction_constraints=False, ratio_threshold=1e6,
                                          max_correction={a: 5.0 for a in m.axis_names}))
    ok = ~out.flags["uncompensable"]
    assert ok.mean() > 0.9
    res = np.abs(out.residual_f) * out.relevant
    assert np.all(res[ok, :3] <= 1e-6) and np.all(res[ok, 3:] <= 1e-9)


@pytest.mark.parametrize("strategy", ["optimized", "regular"])
def test_no_points_is_not_an_error(strategy: str) -> None:
    m = machine_from_dict(demo_dict())
    out = compensate_points(m, np.zeros((0, 5)), [FACE], np.zeros(0, int), strategy)
    assert out.correction.shape == (0, 5) and out.iterations == 0


def test_axes_that_never_move_get_no_correction_unless_free() -> None:
    """3+2 work: B and C clamped for the whole program stay exactly where programmed."""
    m = machine_from_dict(demo_dict())
    cmd = _path(50)
    cmd[:, 3] = 25.0
    cmd[:, 4] = 40.0
    held = compensate_points(m, cmd, [FACE], np.zeros(50, int), "optimized")
    assert np.all(held.correction[:, 3:] == 0.0)
    free = compensate_points(m, cmd, [FACE], np.zeros(50, int), "optimized",
                             make_settings(m, idle_axes="free"))
    assert np.max(np.abs(free.correction[:, 3:])) > 1e-6
    assert not free.flags["uncompensable"].any()


def test_axes_that_never_move_carry_no_rules_and_do_not_couple_the_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Their corrections are 0 by the bounds, so their rules (a hold over the whole program, or
    a canned cycle's rotary hold) are left out: every idle run is then one of a moving axis,
    and the result is the one with the rules (which the bounds imply)."""
    import solver.lp as lp
    from solver.lp.direction import step_rules

    m = machine_from_dict(demo_dict())
    cmd = _path(60)
    cmd[:, 3], cmd[:, 4] = 25.0, 40.0
    seen: list[object] = []
    orig = lp.solve

    def spy(problem, **kw):  # type: ignore[no-untyped-def]
        seen.append(kw["rules"])
        return orig(problem, **kw)

    monkeypatch.setattr(lp, "solve", spy)
    holds = np.zeros((59, 5), dtype=bool)
    holds[10:20, 3:] = True  # as a cycle's rotary hold would be
    out = compensate_points(m, cmd, [FACE], np.zeros(60, int), "optimized", hold_steps=holds)
    rules = seen[0]
    assert not rules.hold[:, 3:].any() and not rules.sign[:, 3:].any()  # type: ignore[attr-defined]
    full = step_rules(cmd, "monotone", True, holds)
    assert full.hold[:, 3:].all()  # what they would have had
    monkeypatch.setattr(lp, "solve", orig)
    monkeypatch.setattr(lp.direction, "step_rules",
                        lambda nominal, policy, enabled, hold=None, free=None:
                        step_rules(nominal, policy, enabled, holds))  # fmt: skip
    with_rules = compensate_points(m, cmd, [FACE], np.zeros(60, int), "optimized",
                                   hold_steps=holds)  # fmt: skip
    np.testing.assert_allclose(out.correction, with_rules.correction, atol=1e-9)
    assert np.all(out.correction[:, 3:] == 0.0)


def test_the_outcome_does_not_depend_on_the_thread_count(monkeypatch: pytest.MonkeyPatch) -> None:
    import solver.compensation as comp
    import solver.lp.fastpath as fp

    # small batches, so kinematics and fast path split into many pieces to share out
    monkeypatch.setattr(comp, "CHUNK", 37)
    monkeypatch.setattr(fp, "CHUNK", 29)
    m = machine_from_dict(demo_dict())
    n = 300
    t = np.linspace(0, 1, n)
    cmd = _path(n)
    cmd[:, 0] = 100 + 0.02 * np.sin(40 * t)  # reversing X: the repair has windows to solve
    cmd[:, 2] = -200.0
    outs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("VECOMP_LP_THREADS", threads)
        outs.append(compensate_points(m, cmd, [FACE, ALL], (np.arange(n) // 50) % 2,
                                      "optimized", make_settings(m)))  # fmt: skip
    one, two = outs
    np.testing.assert_array_equal(one.correction, two.correction)
    np.testing.assert_array_equal(one.residual, two.residual)
    for name in one.flags:
        np.testing.assert_array_equal(one.flags[name], two.flags[name])
    assert one.flags["reversal_held"].any()


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_pts=st.integers(1, 40),
    p_hold=st.sampled_from([0.0, 0.3, 0.8]),
)
def test_snap_holds_sets_each_held_run_to_its_first_point(
    seed: int, n_pts: int, p_hold: float
) -> None:
    """Against the definition, point by point: a held step copies its earlier point."""
    rng = np.random.default_rng(seed)
    delta = rng.standard_normal((n_pts, 5))
    hold = rng.random((max(n_pts - 1, 0), 5)) < p_hold
    hold[:, :2] = False  # axes without any hold stay as they are
    want = delta.copy()
    for k in range(1, n_pts):
        want[k, hold[k - 1]] = want[k - 1, hold[k - 1]]
    got = _snap_holds(delta, hold)
    assert np.array_equal(got, want)
    assert got is not delta or n_pts < 2
    mine = delta.copy()
    assert _snap_holds(mine, hold, in_place=True) is mine
    assert np.array_equal(mine, want)


def test_outcome_residual_is_the_twist_at_the_corrections_written() -> None:
    """The outcome's residual is the nonlinear model's at the final corrections, at every
    point: also after the later steps, which compute it again only for the points they move
    (a mixed program: face passes, five-axis sweeps, canned cycles; two steps). Its error is
    the nominal twist."""
    import solver.api as api
    from bench.generate import program_text

    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    r = api.compensate_program(program_text(12000), machine, "optimized", (),
                               api.CompensateOptions(include_points=False))  # fmt: skip
    out = r.outcome
    assert out.iterations >= 2
    k = Kinematics(machine)
    want, _ = k.residual_twist_numpy(k.to_internal(out.commands),
                                     k.to_internal(out.commands + out.correction))  # fmt: skip
    np.testing.assert_allclose(out.residual, want, rtol=0, atol=1e-12)
    # and its error is the nominal one, unfiltered (held from the start, not formed again)
    nominal, _ = k.residual_twist_numpy(k.to_internal(out.commands), k.to_internal(out.commands))
    np.testing.assert_allclose(out.error, nominal, rtol=0, atol=1e-12)
    assert not np.allclose(out.error, out.error_f)  # the flank passes' frames rotate it


def test_later_steps_on_a_sub_path_give_the_whole_paths_outcome(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The second step solved on the sub-path it changes (`lp.solve_local`) gives the outcome
    of the whole-path solve, field by field and bit for bit; so does a sub-path attempt that
    has to give up (the whole path is then solved, from the same state)."""
    import solver.api as api
    import solver.compensation as comp
    import solver.lp.local as local
    from bench.generate import program_text

    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    text = program_text(12000)
    used: list[bool] = []
    real = comp.lp.solve_local

    def spy(*args: object, **kwargs: object) -> object:
        got = real(*args, **kwargs)  # type: ignore[arg-type]
        used.append(got is not None)
        return got

    monkeypatch.setattr(comp.lp, "solve_local", spy)

    def outcome() -> comp.Outcome:
        r = api.compensate_program(text, machine, "optimized", (),
                                   api.CompensateOptions(include_points=False))  # fmt: skip
        return r.outcome

    monkeypatch.setattr(comp, "LOCAL_STEPS", False)
    whole = outcome()
    assert whole.iterations >= 2 and not used
    monkeypatch.setattr(comp, "LOCAL_STEPS", True)
    for share, expect in ((local.MAX_SHARE, True), (0.0, False)):
        monkeypatch.setattr(local, "MAX_SHARE", share)
        used.clear()
        got = outcome()
        assert used and all(u == expect for u in used)
        for name in whole.__dataclass_fields__:
            a, b = getattr(got, name), getattr(whole, name)
            if isinstance(a, dict):
                for key in a:
                    np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}.{key}")
            elif isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b, err_msg=name)
            else:
                assert a == b, name


def test_a_sub_path_steps_settled_points_are_those_a_comparison_with_keep_finds() -> None:
    """`_settled_in_place` against the whole-path rule (snap, then compare with keep): a held
    run whose first point the sub-path's solve moved carries the change outside the sub-path,
    and a held row the solve moved and the snap set back counts as left alone."""
    from solver.compensation import _settled_in_place
    from solver.lp import LocalSolution

    rng = np.random.default_rng(1)
    N, n = 40, 3
    keep = rng.standard_normal((N, n))
    hold = np.zeros((N - 1, n), dtype=bool)
    hold[9:15, 2] = True  # points 10..15 hold axis 2 to point 9
    hold[24:27, 1] = True  # points 25..27 hold axis 1 to point 24
    keep = _snap_holds(keep, hold)
    keep[30] = np.nan  # a point to solve
    idx = np.arange(5, 13)  # a stretch of the sub-path: the run 9..15 crosses its end
    solved = keep.copy()
    solved[9, 2] += 0.5  # the run's first point moved: 13..15 follow it when snapped
    solved[6, 0] += 0.25
    solved[25, 1] += 1e-12  # moved within the hold's tolerance: the snap sets it back
    solved[30] = 0.0
    idx = np.concatenate([idx, [23, 24, 25, 26, 29, 30, 31]])
    want_delta = _snap_holds(solved, hold)
    want_same = np.all(np.isfinite(keep), axis=1) & np.all(want_delta == keep, axis=1)
    buffer = keep.copy()
    buffer[idx] = solved[idx]
    local = LocalSolution(delta=buffer, status=np.zeros(N, dtype=np.int8),
                          reversal_held=np.zeros(N, dtype=bool), general=np.zeros(N, dtype=bool),
                          beyond=np.zeros((N, 2), dtype=bool), idx=idx,
                          before=keep[idx])  # fmt: skip
    delta, same = _settled_in_place(local, hold, np.all(np.isfinite(keep), axis=1))
    assert delta is buffer
    np.testing.assert_array_equal(delta, want_delta)
    np.testing.assert_array_equal(same, want_same)
    assert not same[[6, 9, 12, 13, 14, 15, 30]].any() and same[[0, 20, 25, 26, 27]].all()


def test_batched_command_sums_are_the_whole_array_sums() -> None:
    """`_chunked_twist` with added arrays (the correction, an imposed one, one row broadcast)
    gives the twist of the summed commands exactly, across batch boundaries."""
    from solver.compensation import CHUNK, _chunked_twist

    m = machine_from_dict(demo_dict())
    k = Kinematics(m)
    rng = np.random.default_rng(5)
    n_pts = CHUNK + 1234
    q0 = k.to_internal(random_commands(rng, m, n_pts))
    delta = rng.normal(0.0, 1e-3, q0.shape)
    imposed = np.where(rng.random(q0.shape) < 0.1, rng.normal(0.0, 1e-3, q0.shape), 0.0)
    row = rng.normal(0.0, 1e-3, (1, q0.shape[1]))
    for plus in ((delta,), (delta, imposed), (delta, row)):
        total = q0.copy()
        for p in plus:
            total = total + p
        got, got_out = _chunked_twist(k, q0, q0, *plus)
        want, want_out = _chunked_twist(k, q0, total)
        assert np.array_equal(got, want) and np.array_equal(got_out, want_out)
    assert not np.array_equal(_chunked_twist(k, q0, q0, delta)[0], _chunked_twist(k, q0, q0)[0])


@pytest.mark.parametrize("tail", [(6,), (6, 5)])
def test_feature_frames_rotate_their_points_only(tail: tuple[int, ...]) -> None:
    """FeatureFrames.apply: the frame's points rotated half by half (H x), the others copied
    as they are; the input left alone unless in place (batches of CHUNK rows: several here)."""
    from solver.compensation import CHUNK, FeatureFrames
    from solver.relevance import to_feature_frame

    rng = np.random.default_rng(5)
    shape = (2 * CHUNK + 123, *tail)
    x = rng.normal(size=shape)
    idx = np.sort(rng.choice(shape[0], size=shape[0] // 3, replace=False))
    Q, _ = np.linalg.qr(rng.normal(size=(idx.size, 3, 3)))
    frames = FeatureFrames(idx, Q)
    before = x.copy()
    got = frames.apply(x)
    assert np.array_equal(x, before)
    want = x.copy()
    want[idx] = to_feature_frame(Q, x[idx])
    assert np.array_equal(got, want)
    inplace = frames.apply(x, in_place=True)
    assert inplace is x and np.array_equal(x, want)
