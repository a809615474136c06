"""NMPC controller (thesis §4.4-4.5, eq. 4.24): tracking, bounds, warm start, fallback, beta2 and energy,
the C step against its numpy twin."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from ecobench.control.nmpc import NmpcController
from ecobench.control.prediction_model import PredictionModel
from ecobench.errors import InputError
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.params.presets import load_preset

N = 10


def make(params, **options) -> NmpcController:
    """Controllers in numpy on the CasADi virtual machine (no C compile for every configuration of
    the unit tests; the C step is tested against this twin below)."""
    options.setdefault("compiled", False)
    return NmpcController(params, **options)


@pytest.fixture(scope="module")
def forest():
    return load_preset("forest-litio")


def closed_loop(ctrl: NmpcController, ref: np.ndarray, beta2: float, v0: float = 0.0, grade_pct: float = 0.0):
    """Run the controller on its own model (1 s RK4 steps): speeds, torques, final state."""
    step_fn = ctrl.model.step_function(ctrl.sample_time_s)
    x = np.array([0.0, v0, 0.0])
    speeds, torques = [], []
    for k in range(len(ref) - N):
        step = ctrl.make_step(x, ref[k + 1:k + 1 + N], beta2, grade_pct)
        x = np.asarray(step_fn(x, step.torque_nm, grade_pct)).reshape(-1)
        x[1] = max(x[1], 0.0)
        speeds.append(x[1])
        torques.append(step.torque_nm)
    return np.array(speeds), np.array(torques), x


def test_tracks_feasible_reference_with_beta2_zero(forest):
    ctrl = make(forest)
    ref = np.concatenate([np.linspace(0.0, 10.0, 21), np.full(20, 10.0), np.linspace(10.0, 0.0, 16), np.zeros(12)])
    speeds, _, _ = closed_loop(ctrl, ref, beta2=0.0)
    err = speeds - ref[1:1 + len(speeds)]
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert np.max(np.abs(err)) < 0.2
    assert ctrl.stats["failures"] == 0


def test_respects_torque_bounds_and_torque_limit():
    bench = load_preset("test-bench")
    ctrl = make(bench)
    veh = bench.vehicle
    for v0 in (2.0, 6.0, 9.0):
        ctrl.reset()
        step = ctrl.make_step(np.array([0.0, v0, 0.0]), np.full(N, veh.speed_max_mps), beta2=0.0)
        assert step.success
        plan = step.plan_torque_nm
        assert np.all(plan >= veh.torque_min_nm - 1e-6) and np.all(plan <= veh.torque_max_nm + 1e-6)
        # first move: the exact envelope at the measured speed; later moves: the smooth envelope
        # (within its documented log(K)/k = 3.2 Nm of the exact one) at the predicted speeds
        assert step.torque_nm <= float(torque_limit_nm(v0, bench.torque_limit)) + 1e-6
        limits = torque_limit_nm(step.predicted_speed_mps[:-1], bench.torque_limit)
        assert np.all(plan <= limits + 3.3)
        # the limit binds: asking for v_max from 6 m/s must use the envelope, not T_max
        if v0 == 6.0:
            assert step.torque_nm == pytest.approx(float(torque_limit_nm(v0, bench.torque_limit)), abs=0.5)
        assert np.all(step.predicted_speed_mps <= veh.speed_max_mps + 1e-6)


def test_speed_stays_in_bounds_when_stopping(forest):
    ctrl = make(forest)
    step = ctrl.make_step(np.array([0.0, 3.0, 0.0]), np.zeros(N), beta2=0.0)
    assert step.success
    assert np.all(step.predicted_speed_mps >= -1e-6)
    assert step.predicted_speed_mps[-1] < 0.05


def test_warm_start_needs_fewer_iterations(forest):
    ctrl = make(forest)
    state, ref = np.array([0.0, 5.0, 0.0]), np.linspace(6.0, 10.0, N)
    first = ctrl.make_step(state, ref, beta2=1.0)
    second = ctrl.make_step(state, ref, beta2=1.0)
    assert first.success and second.success
    assert second.iterations < first.iterations
    ctrl.reset()
    cold = ctrl.make_step(state, ref, beta2=1.0)
    assert cold.iterations == first.iterations


def test_fallback_when_solver_cannot_finish(forest):
    # steep descent at v_max: even full braking cannot keep v <= v_max, no plan is feasible
    ctrl = make(forest)
    state = np.array([0.0, forest.vehicle.speed_max_mps, 0.0])
    step = ctrl.make_step(state, np.full(N, 30.0), beta2=0.0, grade_pct=-60.0)
    assert not step.success and step.fallback
    assert np.isfinite(step.torque_nm)
    assert forest.vehicle.torque_min_nm <= step.torque_nm <= forest.vehicle.torque_max_nm
    # a good solve, then a failing one: the shifted previous plan is applied
    ok = ctrl.make_step(np.array([0.0, 20.0, 0.0]), np.full(N, 20.0), beta2=0.0)
    assert ok.success
    bad = ctrl.make_step(state, np.full(N, 30.0), beta2=0.0, grade_pct=-60.0)
    assert bad.fallback
    expected = np.clip(np.append(ok.plan_torque_nm[1:], ok.plan_torque_nm[-1]),
                       forest.vehicle.torque_min_nm, forest.vehicle.torque_max_nm)
    np.testing.assert_allclose(bad.plan_torque_nm, expected)
    st = ctrl.stats
    assert st["fallbacks"] == 2 and st["failures"] == 2 and st["steps"] == 3


def test_iteration_limit_is_counted_not_raised(forest):
    ctrl = make(forest, max_iter=0)
    step = ctrl.make_step(np.array([0.0, 2.0, 0.0]), np.linspace(3.0, 12.0, N), beta2=1.0)
    assert not step.success
    assert step.fallback or "feasible iterate" in step.status
    assert ctrl.stats["failures"] == 1


def test_raising_beta2_never_raises_energy(forest):
    # fixed open-loop scenario: the urban start of WLTC class 1, the controller on its own model
    from ecobench.data.cycles import load_cycle

    cycle = load_cycle("wltc-class-1")
    ref = np.asarray(cycle.speed_at(np.arange(0.0, 90.0) + cycle.time_s[0]), dtype=float)
    energies = []
    for beta2 in (0.0, 1.0, 2.0, 5.0):
        ctrl = make(forest)
        _, _, x = closed_loop(ctrl, ref, beta2=beta2)
        energies.append(x[2])
    assert all(b <= a + 1e-6 * abs(a) for a, b in zip(energies, energies[1:])), energies
    assert energies[-1] < 0.97 * energies[0]


def test_reference_form_uses_more_energy_as_beta2_rises(forest):
    """The plain thesis form (the reference problem of benchmarks/bench_nmpc.py) is the one that does not
    have that property."""
    from ecobench.data.cycles import load_cycle

    cycle = load_cycle("wltc-class-1")
    ref = np.asarray(cycle.speed_at(np.arange(0.0, 90.0) + cycle.time_s[0]), dtype=float)
    energies = []
    for beta2 in (0.0, 5.0):
        ctrl = make(forest, form="reference")
        _, _, x = closed_loop(ctrl, ref, beta2=beta2)
        energies.append(x[2])
    assert energies[1] > energies[0]


def test_no_efficiency_reward_for_spending_energy_at_rest(forest):
    """At rest with v_ref = 0 the plain -eta reward pushes the bike off and brakes it again to sit
    near the efficiency centre, spending battery energy; the shipped loss term keeps it still."""
    state, ref = np.zeros(3), np.zeros(N)
    plain = make(forest, efficiency_term="plain").make_step(state, ref, beta2=1.0)
    shipped = make(forest).make_step(state, ref, beta2=1.0)
    assert plain.success and shipped.success
    assert np.max(np.abs(plain.plan_torque_nm)) > 30.0
    assert plain.predicted_energy_ws.max() > 100.0
    assert np.max(np.abs(shipped.plan_torque_nm)) < 1.0
    assert np.max(np.abs(shipped.predicted_energy_ws)) < 1.0
    assert np.max(shipped.predicted_speed_mps) < 0.01


def test_no_efficiency_reward_for_braking_while_coasting(forest):
    """Coasting down with the reference equal to the bike's own coast-down: the plain reward brakes
    at ~T_c to collect efficiency points (leaving the reference); the shipped term just coasts."""
    coast = PredictionModel(forest).step_function(1.0)
    state = np.array([0.0, 6.0, 0.0])
    ref, x = [], state.copy()
    for _ in range(N):
        x = np.asarray(coast(x, 0.0, 0.0)).reshape(-1)
        ref.append(x[1])
    ref = np.array(ref)
    # beta2 = 0.1: the economic weight this test was written for (nmpc.ECONOMY_WEIGHT = 10); with
    # much more weight the shipped plan rightly starts to trade a little speed for less drag
    plain = make(forest, efficiency_term="plain").make_step(state, ref, beta2=1.0)
    shipped = make(forest).make_step(state, ref, beta2=0.1)
    assert plain.success and shipped.success
    assert np.max(np.abs(plain.plan_torque_nm)) > 30.0
    assert np.max(np.abs(plain.predicted_speed_mps[1:] - ref)) > 0.5
    assert np.max(np.abs(shipped.plan_torque_nm)) < 2.0
    assert np.max(np.abs(shipped.predicted_speed_mps[1:] - ref)) < 0.05
    assert shipped.predicted_energy_ws[-1] < 5.0  # nothing spent (a little regeneration is fine)


def test_energy_budget_limits_the_plan(forest):
    # 100 Ws left, a hard acceleration asked: the plan regenerates first, then stays in budget
    ctrl = make(forest, energy_budget_ws=1000.0)
    step = ctrl.make_step(np.array([0.0, 5.0, 900.0]), np.linspace(2.0, 20.0, N), beta2=0.0)
    assert step.success
    assert step.predicted_energy_ws.max() <= 100.0 + 1e-3
    free = make(forest).make_step(np.array([0.0, 5.0, 900.0]), np.linspace(2.0, 20.0, N), beta2=0.0)
    assert free.predicted_energy_ws[-1] > 1000.0


def test_reference_form_is_the_reference_problem(forest):
    ctrl = make(forest, form="reference")
    model = ctrl.model
    assert ctrl.energy_scale_ws == 3600.0 and ctrl.effort_weight == 1e-3 and ctrl.beta1 == 1.0
    assert (model.veh.torque_min_nm, model.veh.torque_max_nm, model.veh.speed_max_mps) == (-220.0, 280.0, 30.0)
    # eta uses |T| and is floored at 5 %
    assert float(model.efficiency_pct(5.0, -60.0)) == pytest.approx(float(model.efficiency_pct(5.0, 60.0)))
    assert float(model.efficiency_pct(60.0, 280.0)) == pytest.approx(5.0)
    # P/eta motoring, P*eta generating
    eta = float(model.efficiency_pct(10.0, 50.0)) / 100
    p_mech = 50.0 * 10.0 / forest.vehicle.wheel_radius_m
    assert float(model.battery_power_w(10.0, 50.0)) == pytest.approx(p_mech / eta)
    assert float(model.battery_power_w(10.0, -50.0)) == pytest.approx(-p_mech * eta)


def test_deterministic(forest):
    ref = np.linspace(0.0, 12.0, 40)
    runs = []
    for _ in range(2):
        speeds, torques, _ = closed_loop(make(forest), ref, beta2=2.0)
        runs.append(np.concatenate([speeds, torques]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_stats_report_solve_times(forest):
    ctrl = make(forest)
    for v in (0.0, 1.0, 2.0):
        ctrl.make_step(np.array([0.0, v, 0.0]), np.full(N, v + 1.0), beta2=0.5)
    st = ctrl.stats
    assert st["steps"] == 3
    for key in ("solve_time_median_s", "solve_time_p90_s", "solve_time_p99_s", "solve_time_max_s", "solve_cpu_median_s"):
        assert 0.0 < st[key] < 1.0
    assert st["solve_time_median_s"] <= st["solve_time_max_s"]


def test_bad_input(forest):
    with pytest.raises(InputError, match="unknown NMPC form"):
        make(forest, form="fancy")
    with pytest.raises(InputError, match="efficiency term"):
        make(forest, efficiency_term="gated")
    empty = forest.model_copy(update={"efficiency": None})
    with pytest.raises(InputError, match=r"\[efficiency\]"):
        make(empty)


TWIN_CASES = {
    "shipped": ("forest-litio", {}),
    "shipped, reduced Hessian reflected": ("forest-litio", {"convexify": "reduced"}),
    "shipped, blocks reflected always": ("forest-litio", {"convexify": "blocks"}),
    "reference": ("forest-litio", {"form": "reference"}),
    "torque limit, control horizon": ("test-bench", {"control_horizon_steps": 4}),
}


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("case", list(TWIN_CASES))
def test_the_c_step_is_its_numpy_twin(case):
    """Over a closed loop that starts at rest and runs every beta2 region (nonconvex reduced
    Hessians, retries, the torque envelope), the compiled step gives the numpy step's plans, statuses
    and iteration counts, fed the same measured states."""
    from ecobench.data.cycles import load_cycle

    name, options = TWIN_CASES[case]
    params = load_preset(name)
    compiled, twin = NmpcController(params, compiled=True, **options), make(params, **options)
    assert compiled.compiled and not twin.compiled
    cycle = load_cycle("wltc-class-1")
    scale = 0.5 if name == "test-bench" else 1.0
    ref = scale * np.asarray(cycle.speed_at(np.arange(0.0, 140.0) + cycle.time_s[0]), dtype=float)
    step_fn = compiled.model.step_function(1.0)
    x = np.zeros(3)
    for k in range(120):
        beta2 = (0.0, 1.0, 2.0, 5.0)[(k // 30) % 4]
        a, b = compiled.make_step(x, ref[k + 1:k + 1 + N], beta2), twin.make_step(x, ref[k + 1:k + 1 + N], beta2)
        np.testing.assert_allclose(a.plan_torque_nm, b.plan_torque_nm, atol=1e-5, rtol=0)
        np.testing.assert_allclose(a.predicted_speed_mps, b.predicted_speed_mps, atol=1e-6, rtol=0)
        assert (a.status, a.iterations, a.success, a.fallback) == (b.status, b.iterations, b.success, b.fallback)
        x = np.asarray(step_fn(x, a.torque_nm, 0.0)).reshape(-1)
        x[1] = max(x[1], 0.0)
    assert compiled.stats["iterations_mean"] > 1.5


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler on this machine")
def test_compiled_eigen_decomposition(forest):
    """The C solver's eigen-decomposition (the reduced Hessian's convexification) against numpy."""
    import ctypes

    lib = NmpcController(forest, compiled=True)._library
    ptr = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 17):
        for _ in range(20):
            a = rng.normal(size=(n, n))
            a = np.asfortranarray(a + a.T)
            a[:, -1] = a[-1, :] = 0.0       # a zero row: a zero eigenvalue
            vec, val, scratch = np.zeros((n, n), order="F"), np.zeros(n), np.zeros(n)
            lib.ecb_symmetric_eigen(n, *(x.ctypes.data_as(ptr) for x in (a, vec, val, scratch)))
            np.testing.assert_allclose((vec * val) @ vec.T, a, atol=1e-12)
            np.testing.assert_allclose(np.sort(val), np.linalg.eigvalsh(a), atol=1e-12)


def test_a_failed_first_attempt_is_retried_from_the_feed_forward_plan(forest):
    ctrl = make(forest)
    ctrl.make_step(np.array([0.0, 6.0, 0.0]), np.full(N, 6.0), beta2=0.0)
    ctrl._buf.rec.inject = 1    # the warm-started attempt reports a solver error
    step = ctrl.make_step(np.array([0.0, 6.0, 0.0]), np.full(N, 7.0), beta2=0.0)
    assert step.success and not step.fallback and ctrl._buf.rec.attempts == 2
    assert step.predicted_speed_mps[-1] == pytest.approx(7.0, abs=0.01)


def test_rows_that_cannot_bind_leave_the_qp_unchanged(forest):
    """The solver leaves out of each QP the rows no step within the torque bounds can reach; the
    steps are those of the full QP (here with an energy budget that binds)."""
    state, ref = np.array([0.0, 3.0, 500.0]), np.concatenate([np.linspace(4.0, 12.0, 6), np.full(4, 12.0)])
    dropped, kept = make(forest, energy_budget_ws=1500.0), make(forest, energy_budget_ws=1500.0)
    # controllers of one configuration share their functions: the full-QP one gets its own
    dropped._functions, kept._functions = (dataclasses.replace(c._functions) for c in (dropped, kept))
    kept._functions.keep_all_rows = True
    for beta2 in (0.0, 2.0, 2.0, 5.0):
        a, b = dropped.make_step(state, ref, beta2), kept.make_step(state, ref, beta2)
        np.testing.assert_allclose(a.plan_torque_nm, b.plan_torque_nm, atol=1e-7)
        assert a.iterations == b.iterations
    assert a.predicted_energy_ws.max() > 0.99 * 1000.0     # the budget binds
    assert dropped._functions.rows_left_out > 0 and kept._functions.rows_left_out == 0


def test_the_condensing_refuses_a_problem_without_the_shooting_structure():
    import casadi as ca

    from ecobench.control.nmpc import _check_defect_structure

    w = ca.SX.sym("w", 4)
    good = ca.vertcat(w[2] - w[0], w[3] - w[2] - w[1])
    _check_defect_structure(ca.jacobian(good, w), 2)
    with pytest.raises(RuntimeError, match="multiple-shooting structure"):
        _check_defect_structure(ca.jacobian(ca.vertcat(w[2] - w[0] - w[3], w[3] - w[2] - w[1]), w), 2)


def test_torque_rate_penalty_is_available_and_off_by_default(forest):
    assert make(forest).rate_weight == 0.0
    state, ref = np.array([0.0, 4.0, 0.0]), np.concatenate([np.full(5, 8.0), np.full(5, 2.0)])
    free = make(forest).make_step(state, ref, beta2=0.0)
    smooth = make(forest, torque_rate_weight=50.0).make_step(state, ref, beta2=0.0)
    assert free.success and smooth.success
    def roughness(step):
        return float(np.sum(np.diff(np.concatenate([[0.0], step.plan_torque_nm])) ** 2))
    assert roughness(smooth) < 0.5 * roughness(free)


def test_control_horizon_holds_the_torque(forest):
    ctrl = make(forest, control_horizon_steps=3)
    state, ref = np.array([0.0, 4.0, 0.0]), np.linspace(5.0, 12.0, N)
    for _ in range(2):  # cold, then warm-started
        step = ctrl.make_step(state, ref, beta2=1.0)
        assert step.success
        np.testing.assert_allclose(step.plan_torque_nm[3:], step.plan_torque_nm[2], atol=1e-6)
    assert not np.allclose(step.plan_torque_nm[:3], step.plan_torque_nm[2])


def test_grade_enters_the_shipped_form_only(forest):
    state, ref = np.array([0.0, 8.0, 0.0]), np.full(N, 8.0)
    flat = make(forest).make_step(state, ref, beta2=0.0, grade_pct=0.0)
    hill = make(forest).make_step(state, ref, beta2=0.0, grade_pct=np.full(N, 5.0))
    veh = forest.vehicle
    extra = veh.mass_kg * veh.gravity_mps2 * np.sin(np.arctan(0.05)) * veh.wheel_radius_m
    assert np.mean(hill.plan_torque_nm - flat.plan_torque_nm) == pytest.approx(extra, rel=0.05)
    ref_flat = make(forest, form="reference").make_step(state, ref, beta2=0.0, grade_pct=0.0)
    ref_hill = make(forest, form="reference").make_step(state, ref, beta2=0.0, grade_pct=5.0)
    np.testing.assert_allclose(ref_flat.plan_torque_nm, ref_hill.plan_torque_nm)


def test_solver_error_falls_back_instead_of_raising(forest):
    ctrl = make(forest)
    ok = ctrl.make_step(np.array([0.0, 6.0, 0.0]), np.full(N, 6.0), beta2=0.0)
    ctrl._buf.rec.inject = 3    # both attempts report a solver error
    step = ctrl.make_step(np.array([0.0, 6.0, 0.0]), np.full(N, 6.0), beta2=0.0)
    assert step.fallback and not step.success and "solver error" in step.status
    np.testing.assert_allclose(step.plan_torque_nm[:-1], ok.plan_torque_nm[1:])
    assert ctrl.stats["fallbacks"] == 1


def test_bad_step_input(forest):
    ctrl = make(forest)
    with pytest.raises(InputError, match="3 finite numbers"):
        ctrl.make_step(np.array([0.0, np.nan, 0.0]), np.zeros(N), beta2=0.0)
    with pytest.raises(InputError, match=f"{N} values"):
        ctrl.make_step(np.zeros(3), np.zeros(N - 3), beta2=0.0)
    with pytest.raises(InputError, match="beta2"):
        ctrl.make_step(np.zeros(3), np.zeros(N), beta2=-1.0)
    with pytest.raises(InputError, match="finite"):
        ctrl.make_step(np.zeros(3), np.r_[np.zeros(N - 1), np.nan], beta2=0.0)
    with pytest.raises(InputError, match="finite"):
        ctrl.make_step(np.zeros(3), np.zeros(N), beta2=0.0, grade_pct=np.r_[np.inf, np.zeros(N - 1)])
    assert ctrl.stats["steps"] == 0
    # nothing of the refused calls stayed behind
    step = ctrl.make_step(np.zeros(3), np.zeros(N), beta2=0.0)
    assert step.success and np.max(np.abs(step.plan_torque_nm)) < 1.0


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler on this machine")
def test_bad_step_input_compiled(forest):
    ctrl = NmpcController(forest, compiled=True)
    with pytest.raises(InputError, match="finite"):
        ctrl.make_step(np.zeros(3), np.r_[np.zeros(N - 1), np.nan], beta2=0.0)
    assert ctrl.stats["steps"] == 0


def test_solver_sources_are_in_the_xi_cache_key():
    """The xi-curve cache key hashes nmpc.py; nmpc.py carries the hash of the solver's sources."""
    import hashlib
    from pathlib import Path

    from ecobench.control import nmpc, nmpc_sqp

    digest = hashlib.sha256(Path(nmpc_sqp.__file__).read_bytes() + nmpc_sqp.C_SOURCE.read_bytes()).hexdigest()
    assert nmpc.SOLVER_SOURCES_SHA256 == digest, f"set SOLVER_SOURCES_SHA256 in ecobench/control/nmpc.py to {digest}"


def test_hessian_blocks_reflected_in_place():
    """The blocks of a multiple-shooting Hessian (T_k with v_k) get ``|lambda|`` (at least the
    margin); a positive definite block is left as it was (to rounding)."""
    from ecobench.control.nmpc_sqp import hessian_blocks, reflect_blocks

    ctrl = make(load_preset("forest-litio"))
    blocks = hessian_blocks(ctrl._functions.derivs.sparsity_out(4))
    assert [0] in blocks and [1, N] in blocks and all(len(b) <= 2 for b in blocks)
    rng = np.random.default_rng(5)
    hess = np.zeros((2 * N, 2 * N))
    for b in blocks:
        a = rng.normal(size=(len(b), len(b)))
        hess[np.ix_(b, b)] = a + a.T
    hess[np.ix_(blocks[1], blocks[1])] = [[2.0, 0.5], [0.5, 1.0]]          # positive definite
    before = hess.copy()
    assert reflect_blocks(hess, blocks, 1e-7)
    for b in blocks:
        np.testing.assert_allclose(np.linalg.eigvalsh(hess[np.ix_(b, b)]),
                                   np.sort(np.maximum(np.abs(np.linalg.eigvalsh(before[np.ix_(b, b)])), 1e-7)), atol=1e-12)
    np.testing.assert_allclose(hess[np.ix_(blocks[1], blocks[1])], before[np.ix_(blocks[1], blocks[1])], atol=1e-14)
    assert not np.any(hess[np.ix_(blocks[1], blocks[2])])                  # nothing between blocks


def test_blocks_are_reflected_only_when_the_reduced_hessian_needs_it(forest):
    """The shipped mode changes the curvature (the blocks, as CasADi sqpmethod's eigen-reflect)
    only on iterations whose reduced Hessian is not positive definite: where every reduced Hessian
    is, its plans are those of the reduced mode; over a loop that needs it they differ."""
    from ecobench.data.cycles import load_cycle

    cycle = load_cycle("wltc-class-1")
    ref = np.asarray(cycle.speed_at(np.arange(0.0, 80.0) + cycle.time_s[0]), dtype=float)
    plans = {}
    for mode in ("reduced", "blocks-when-needed", "blocks"):
        ctrl, x, out = make(forest, convexify=mode), np.zeros(3), []
        step_fn = ctrl.model.step_function(1.0)
        for k in range(60):
            step = ctrl.make_step(x, ref[k + 1:k + 1 + N], 0.0 if k < 30 else 2.0)
            out.append((step.torque_nm, step.iterations))
            x = np.asarray(step_fn(x, step.torque_nm, 0.0)).reshape(-1)
            x[1] = max(x[1], 0.0)
        plans[mode] = np.array(out)
    # tracking only (beta2 = 0): convex reduced Hessians, the same solves
    np.testing.assert_array_equal(plans["reduced"][:30], plans["blocks-when-needed"][:30])
    assert not np.array_equal(plans["reduced"][30:], plans["blocks-when-needed"][30:])
    assert plans["blocks"][:, 1].sum() > plans["blocks-when-needed"][:, 1].sum()


def test_without_a_compiler_the_numpy_step_and_the_python_plant_run(forest, monkeypatch):
    """``ECOBENCH_NMPC_COMPILE=0`` (as on a machine without a C compiler): the controller steps in
    numpy and the plant in Python, and a closed-loop trip still runs to its end."""
    from ecobench.sim.plant import Plant
    from ecobench.sim.trip import TripConfig, run_trip

    monkeypatch.setenv("ECOBENCH_NMPC_COMPILE", "0")
    ctrl = NmpcController(forest)
    assert not ctrl.compiled and ctrl._library is None
    plant = Plant(forest, initial_soc=0.5)
    plant.make_step(50.0, 1.0)
    assert plant._fast is None
    s = run_trip(forest, TripConfig(initial_soc=0.5, distance_km=0.3, beta2=1.0, seed=3,
                                    estimate_autonomy=False)).summary()
    assert s["outcome"] != "short" and s["nmpc"]["steps"] > 30 and s["nmpc"]["failures"] == 0


def with_pack_losses(params):
    return params.model_copy(update={"controller": params.controller.model_copy(update={"nmpc_pack_losses": True})})


def test_pack_losses_are_charged_on_the_battery_side_power_when_asked(forest):
    """``[controller] nmpc_pack_losses``: the shipped model adds r0 (P / V_nom)^2 to the
    battery-side power; off by default, and never in the reference form."""
    on = with_pack_losses(forest)
    b = forest.battery
    for v, t in ((10.0, 50.0), (15.0, -30.0), (3.0, 5.0)):
        base = float(PredictionModel(forest).battery_power_w(v, t))
        assert float(PredictionModel(on).battery_power_w(v, t)) == pytest.approx(
            base + b.r0_ohm * (base / b.voltage_nominal_v) ** 2, rel=1e-12)
        assert float(PredictionModel(on, form="reference").battery_power_w(v, t)) == float(
            PredictionModel(forest, form="reference").battery_power_w(v, t))
    assert not forest.controller.nmpc_pack_losses
    from pydantic import ValidationError

    from ecobench.params.schema import Controller
    with pytest.raises(ValidationError):
        Controller(nmpc_pack_losses="yes")   # a switch is true or false, not a word that reads like one


@pytest.mark.slow
def test_with_the_pack_losses_charged_a_small_beta2_no_longer_costs_more():
    """docs/method.md §8 "Where xi rises with beta2": WLTC class 1 from 8.5 % SoC, noise-free, run to
    empty. The thesis's model (motor losses only) covers less at beta2 = 0.25 than at 0; with the
    pack's losses charged the autonomy rises with beta2, and beta2 = 1 goes further than before."""
    from ecobench.sim.trip import TripConfig, run_trip

    forest = load_preset("forest-litio")
    on = with_pack_losses(forest)

    def km(params, beta2):
        cfg = TripConfig(initial_soc=0.085, distance_km=1e4, beta2=beta2, noise=False, run_to_empty=True,
                         estimate_autonomy=False)
        return run_trip(params, cfg).summary()["obtained_km"]

    assert km(forest, 0.25) < km(forest, 0.0)          # the rise the option removes
    charged = [km(on, b) for b in (0.0, 0.25, 1.0)]
    assert charged[0] < charged[1] < charged[2]
    assert charged[2] > 1.1 * km(forest, 1.0)
