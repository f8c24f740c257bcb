"""MPC tracker (eqs 9-25) against hand-computed values, closed forms, simulation and KKT."""

from __future__ import annotations

import math

import numpy as np
import osqp
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from core.kinematics import body_to_world
from core.mpc import (
    CondensedBuilder,
    MpcParams,
    MpcTracker,
    SolveStatus,
    condensed_model,
    control_from_twist,
    cumulative_matrix,
    error_dynamics,
    error_state,
    twist_from_control,
    unconstrained_delta_u,
)
from core.reference import ReferenceGenerator
from core.types import Pose2D, Twist2D

PARAMS = MpcParams()
REF = Twist2D(0.1, 0.0, 0.0)
small = st.floats(min_value=-0.05, max_value=0.05, allow_nan=False)
ref_speed = st.floats(min_value=-0.2, max_value=0.2, allow_nan=False)


def simulate_prediction(
    params: MpcParams,
    ref: Twist2D,
    xe: NDArray[np.float64],
    u_prev: NDArray[np.float64],
    du: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Eq. 16 step by step with u(k+i) = u(k+i-1) + du(k+i) for i < Psi, then held."""
    a, b = error_dynamics(period_s=params.period_s, ref_twist_body=ref)
    x, u, out = xe.copy(), u_prev.copy(), []
    for i in range(params.horizon):
        if i < params.control_horizon:
            u = u + du[i]
        x = a @ x + b @ u
        out.append(x)
    return np.array(out)


# -- the error model ------------------------------------------------------------------------


def test_error_state_hand_computed() -> None:
    # robot facing +y: the world offset (0.1, 0.3) is 0.3 ahead and 0.1 to the right
    xe = error_state(
        reference=Pose2D(1.1, 2.3, math.pi / 2 + 0.1), actual=Pose2D(1.0, 2.0, math.pi / 2)
    )
    np.testing.assert_allclose(xe, [0.3, -0.1, 0.1], atol=1e-15)
    # theta_e is wrapped: 3.1 - (-3.1) = 6.2 -> 6.2 - 2 pi
    xe = error_state(reference=Pose2D(0.0, 0.0, 3.1), actual=Pose2D(0.0, 0.0, -3.1))
    assert xe[2] == pytest.approx(6.2 - 2 * math.pi, abs=1e-15)


def test_error_dynamics_hand_computed() -> None:
    a, b = error_dynamics(period_s=0.05, ref_twist_body=Twist2D(0.1, 0.02, 0.3))
    np.testing.assert_allclose(
        a, [[1.0, 0.015, -0.001], [-0.015, 1.0, 0.005], [0.0, 0.0, 1.0]], atol=1e-16
    )
    np.testing.assert_allclose(b, 0.05 * np.eye(3), atol=1e-16)


def test_twist_control_maps_hand_computed() -> None:
    ref = Twist2D(0.1, 0.05, 0.0)
    t = twist_from_control(u=[0.01, -0.02, 0.003], ref_twist_body=ref, theta_e_rad=0.1)
    # cos(0.1) = 0.99500416527802...
    assert t.vx_mps == pytest.approx(0.099500416527802 - 0.01, abs=1e-14)
    assert t.vy_mps == pytest.approx(0.049750208263901 + 0.02, abs=1e-14)
    assert t.wz_radps == pytest.approx(-0.003, abs=1e-15)
    u = control_from_twist(twist=t, ref_twist_body=ref, theta_e_rad=0.1)
    np.testing.assert_allclose(u, [0.01, -0.02, 0.003], atol=1e-15)


def test_cumulative_matrix_is_paper_i_tilde() -> None:
    i3, z3 = np.eye(3), np.zeros((3, 3))
    np.testing.assert_array_equal(cumulative_matrix(2), np.block([[i3, z3], [i3, i3]]))


# -- the condensed model --------------------------------------------------------------------


@pytest.mark.parametrize(("phi", "psi"), [(3, 2), (1, 1), (4, 4), (6, 3)])
def test_condensed_prediction_matches_step_by_step(phi: int, psi: int) -> None:
    params = MpcParams(horizon=phi, control_horizon=psi)
    ref = Twist2D(0.13, -0.07, 0.4)  # w_r != 0: the general A
    rng = np.random.default_rng(7)
    xe, u_prev, du = rng.normal(size=3), rng.normal(size=3), rng.normal(size=(psi, 3))
    model = condensed_model(params, ref)
    expected = simulate_prediction(params, ref, xe, u_prev, du)
    np.testing.assert_allclose(
        model.predict(error_state=xe, u_prev=u_prev, delta_u=du), expected, atol=1e-14
    )
    a, _ = error_dynamics(period_s=params.period_s, ref_twist_body=ref)
    np.testing.assert_array_equal(model.a_matrix, a)
    for i in range(phi):  # free response blocks are the matrix powers A^(i+1)
        np.testing.assert_allclose(
            model.free_state[3 * i : 3 * i + 3], np.linalg.matrix_power(a, i + 1), atol=1e-15
        )


@settings(max_examples=50, deadline=None)
@given(vx=ref_speed, vy=ref_speed, wz=st.floats(-1.0, 1.0, allow_nan=False))
def test_condensed_cost_matches_direct_sum(vx: float, vy: float, wz: float) -> None:
    """1/2 dU' H dU + f' dU equals eq. 17's sum up to the dU-independent constant."""
    ref = Twist2D(vx, vy, wz)
    model = CondensedBuilder(PARAMS).build(ref)
    rng = np.random.default_rng(3)
    xe, u_prev = rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.05

    def eq17(du: NDArray[np.float64]) -> float:
        x = simulate_prediction(PARAMS, ref, xe, u_prev, du)
        return float(PARAMS.q_weight * np.sum(x * x) + PARAMS.r_weight * np.sum(du * du))

    f = model.gradient(error_state=xe, u_prev=u_prev)
    zero = eq17(np.zeros((2, 3)))
    for _ in range(3):
        du = rng.normal(size=(2, 3)) * 0.1
        d = du.reshape(-1)
        assert 0.5 * d @ model.hessian @ d + f @ d == pytest.approx(eq17(du) - zero, rel=1e-9)


def test_unconstrained_hand_computed_single_step() -> None:
    # Phi = Psi = 1: min q |A xe + T (u_prev + du)|^2 + r |du|^2
    # -> du = -q T (A xe + T u_prev) / (q T^2 + r) = -(100 / 45) (A xe + T u_prev)
    params = MpcParams(horizon=1, control_horizon=1)
    ref = Twist2D(0.1, 0.0, 0.0)
    xe, u_prev = np.array([0.02, -0.01, 0.03]), np.array([0.001, 0.002, -0.003])
    a, _ = error_dynamics(period_s=0.05, ref_twist_body=ref)
    expected = -(100.0 / 45.0) * (a @ xe + 0.05 * u_prev)
    du = unconstrained_delta_u(condensed_model(params, ref), error_state=xe, u_prev=u_prev)
    np.testing.assert_allclose(du[0], expected, atol=1e-15)
    tracker = MpcTracker(params)
    tracker.solve(error_state=np.zeros(3), ref_twist_body=ref)  # u_prev stays 0 at the origin
    np.testing.assert_allclose(tracker.u_prev, 0.0, atol=1e-12)
    result = tracker.solve(error_state=xe, ref_twist_body=ref)
    np.testing.assert_allclose(result.du_sequence[0], -(100.0 / 45.0) * (a @ xe), atol=1e-7)


# -- the tracker: unconstrained and constrained ----------------------------------------------


@settings(max_examples=50, deadline=None)
@given(x=small, y=small, th=small, vx=ref_speed, vy=ref_speed)
def test_unconstrained_matches_closed_form(
    x: float, y: float, th: float, vx: float, vy: float
) -> None:
    ref = Twist2D(vx, vy, 0.0)
    xe = np.array([x, y, th])
    result = MpcTracker(PARAMS).solve(error_state=xe, ref_twist_body=ref)
    assert result.status is SolveStatus.SOLVED
    closed = unconstrained_delta_u(condensed_model(PARAMS, ref), error_state=xe, u_prev=np.zeros(3))
    np.testing.assert_allclose(result.du_sequence, closed, atol=1e-5)
    np.testing.assert_allclose(result.u, closed[0], atol=1e-5)
    expected = twist_from_control(u=result.u, ref_twist_body=ref, theta_e_rad=th)
    assert result.twist_cmd == expected


def test_warm_started_sequence_matches_closed_form() -> None:
    tracker = MpcTracker(PARAMS)
    rng = np.random.default_rng(11)
    for k in range(30):
        ref = Twist2D(0.05 + 0.002 * k, 0.01, 0.0)  # the model changes every tick
        xe = rng.normal(size=3) * 0.02
        u_prev = tracker.u_prev
        result = tracker.solve(error_state=xe, ref_twist_body=ref)
        closed = unconstrained_delta_u(condensed_model(PARAMS, ref), error_state=xe, u_prev=u_prev)
        assert result.status is SolveStatus.SOLVED
        np.testing.assert_allclose(result.du_sequence, closed, atol=1e-6)


def _kkt_certified_solution(
    params: MpcParams,
    ref: Twist2D,
    xe: NDArray[np.float64],
    u_prev: NDArray[np.float64],
    guess: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The exact optimum of eqs 24-25, written out independently and certified by KKT.

    The active set is read off `guess` (any approximate solution); the equality-constrained QP
    on it is solved exactly, then primal feasibility and the multipliers' signs are checked,
    which for a strictly convex QP proves the result is the unique optimum. Returns (3 Psi,).
    """
    n = 3 * params.control_horizon
    model = condensed_model(params, ref)
    h, f = model.hessian, model.gradient(error_state=xe, u_prev=u_prev)
    free = model.free_response(error_state=xe, u_prev=u_prev)
    u_tile = np.tile(u_prev, params.control_horizon)
    rows = np.vstack([np.eye(n), cumulative_matrix(params.control_horizon), model.theta])
    offset = np.concatenate([np.zeros(n), u_tile, free])  # constrained quantity = rows d + offset
    bound = np.concatenate(
        [np.full(n, params.du_max), np.full(n, params.u_max), np.full(free.size, params.xe_max)]
    )
    value = rows @ guess + offset
    upper = np.abs(value - bound) < 1e-5
    lower = np.abs(value + bound) < 1e-5
    act = np.flatnonzero(upper | lower)
    rhs_bound = np.where(upper[act], bound[act], -bound[act]) - offset[act]
    c_a = rows[act]
    kkt = np.block([[h, c_a.T], [c_a, np.zeros((act.size, act.size))]])
    sol = np.linalg.solve(kkt, np.concatenate([-f, rhs_bound]))
    d, lam = sol[:n], sol[n:]
    assert np.all(np.abs(rows @ d + offset) <= bound + 1e-9)  # primal feasible
    assert np.all(np.where(upper[act], lam, -lam) >= -1e-9)  # dual feasible
    return d


def test_u_max_binds() -> None:
    # A 2 m lag asks for u_x of about -9.7 m/s unconstrained; |u| <= 1.5 binds.
    xe = np.array([2.0, 0.3, 0.0])
    closed = unconstrained_delta_u(condensed_model(PARAMS, REF), error_state=xe, u_prev=np.zeros(3))
    assert abs(closed[0, 0]) > PARAMS.u_max
    result = MpcTracker(PARAMS).solve(error_state=xe, ref_twist_body=REF)
    assert result.status is SolveStatus.SOLVED
    assert result.u[0] == pytest.approx(-PARAMS.u_max, abs=1e-6)
    np.testing.assert_array_less(np.abs(result.u), PARAMS.u_max + 1e-6)
    # the command then is v_x = v_xr - u_x = 0.1 + 1.5
    assert result.twist_cmd.vx_mps == pytest.approx(1.6, abs=1e-6)
    expected = _kkt_certified_solution(PARAMS, REF, xe, np.zeros(3), result.du_sequence.reshape(-1))
    np.testing.assert_allclose(result.du_sequence.reshape(-1), expected, atol=1e-4)


def test_du_max_binds() -> None:
    params = MpcParams(du_max=0.01)
    xe = np.array([0.05, -0.02, 0.01])
    result = MpcTracker(params).solve(error_state=xe, ref_twist_body=REF)
    assert result.status is SolveStatus.SOLVED
    assert np.max(np.abs(result.du_sequence)) == pytest.approx(0.01, abs=1e-6)
    expected = _kkt_certified_solution(params, REF, xe, np.zeros(3), result.du_sequence.reshape(-1))
    np.testing.assert_allclose(result.du_sequence.reshape(-1), expected, atol=1e-5)


@pytest.mark.parametrize("ref", [REF, Twist2D(0.1, 0.05, 0.3)])  # general A: full Theta pattern
def test_state_bound_binds(ref: Twist2D) -> None:
    # A sluggish tuning (large R) would leave X_e(k+1) near the 0.52 m lag; xe_max = 0.5 forces
    # du(k) <= (0.5 - 0.52) / T and the first predicted error lands on the bound.
    params = MpcParams(xe_max=0.5, r_weight=1e5)
    xe = np.array([0.52, 0.0, 0.0])
    closed = unconstrained_delta_u(condensed_model(params, ref), error_state=xe, u_prev=np.zeros(3))
    predicted = condensed_model(params, ref).predict(
        error_state=xe, u_prev=np.zeros(3), delta_u=closed
    )
    assert predicted.max() > params.xe_max  # the unconstrained plan violates it
    result = MpcTracker(params).solve(error_state=xe, ref_twist_body=ref)
    assert result.status is SolveStatus.SOLVED
    expected = _kkt_certified_solution(params, ref, xe, np.zeros(3), result.du_sequence.reshape(-1))
    np.testing.assert_allclose(result.du_sequence.reshape(-1), expected, atol=1e-5)
    planned = condensed_model(params, ref).predict(
        error_state=xe, u_prev=np.zeros(3), delta_u=result.du_sequence
    )
    assert planned.max() == pytest.approx(params.xe_max, abs=1e-6)


def test_qp_matrices_hold_the_whole_model() -> None:
    # The fixed sparsity pattern must cover every structural non-zero of [I; I~; Theta] and H,
    # including the w_r couplings (zero in the project's use, Remark 1).
    tracker = MpcTracker(PARAMS)
    for ref in (REF, Twist2D(0.1, 0.05, 0.3), Twist2D(-0.07, 0.12, -0.8)):
        tracker.solve(error_state=np.array([0.01, 0.0, 0.0]), ref_twist_body=ref)
        p_mat, a_mat = tracker.qp_matrices()
        model = condensed_model(PARAMS, ref)
        np.testing.assert_allclose(p_mat.toarray(), np.triu(model.hessian), atol=1e-12)
        expected = np.vstack([np.eye(6), cumulative_matrix(2), model.theta])
        np.testing.assert_allclose(a_mat.toarray(), expected, atol=1e-15)


# -- closed loop ----------------------------------------------------------------------------


def test_closed_loop_discrete_model_converges() -> None:
    """Under eq. 16 the unconstrained loop is linear, z(k+1) = M z(k) with z = [X_e; u(k-1)].

    With the paper's weights M has complex eigenvalues (|lambda| ~ 0.68), so |X_e| itself
    overshoots; the strictly decreasing quantity is the Lyapunov function z' P z of M.
    """
    tracker = MpcTracker(PARAMS)
    model = condensed_model(PARAMS, REF)
    gain = np.linalg.solve(model.hessian, np.hstack((model.grad_state, model.grad_input)))[:3]
    k_x, k_u = gain[:, :3], gain[:, 3:]
    a, t = model.a_matrix, PARAMS.period_s
    closed_loop = np.block([[a - t * k_x, t * (np.eye(3) - k_u)], [-k_x, np.eye(3) - k_u]])
    assert np.max(np.abs(np.linalg.eigvals(closed_loop))) < 0.7
    lyap = scipy.linalg.solve_discrete_lyapunov(closed_loop.T, np.eye(6))

    xe = np.array([0.05, -0.03, 0.02])
    z = np.concatenate([xe, np.zeros(3)])
    values = [z @ lyap @ z]
    b = t * np.eye(3)
    for _ in range(60):
        result = tracker.solve(error_state=xe, ref_twist_body=REF)
        xe = a @ xe + b @ result.u
        z_expected = closed_loop @ z
        np.testing.assert_allclose(np.concatenate([xe, result.u]), z_expected, atol=1e-8)
        z = np.concatenate([xe, result.u])
        values.append(z @ lyap @ z)
    assert np.all(np.diff(values) < 0.0)
    assert np.linalg.norm(xe) < 1e-4


def test_closed_loop_kinematic_robot_tracks_reference() -> None:
    """Reference (eqs 13-15) + MPC + a robot integrating its body twist: offset decays."""
    period = PARAMS.period_s
    reference = ReferenceGenerator(period)
    reference.reset(Pose2D(0.04, -0.03, 0.05))  # initial offset and 0.05 rad heading error
    robot = Pose2D(0.0, 0.0, 0.0)
    tracker = MpcTracker(PARAMS)
    errors = []
    for k in range(120):
        ref_pose = reference.pose
        assert ref_pose is not None
        theta = 0.0 if k < 60 else math.pi / 2  # forward, then left
        state = reference.step(theta_rad=theta, v_linear_mps=0.12)
        xe = error_state(reference=ref_pose, actual=robot)
        errors.append(float(np.linalg.norm(xe)))
        result = tracker.solve(error_state=xe, ref_twist_body=state.body_twist())
        assert result.status.ok
        vx_w, vy_w, wz = body_to_world(result.twist_cmd, robot.heading_rad)
        robot = Pose2D(
            robot.x_m + period * vx_w, robot.y_m + period * vy_w, robot.heading_rad + period * wz
        )
    assert errors[0] > 0.05
    assert max(errors[40:60]) < 1e-3  # settled on the forward leg
    assert errors[-1] < 1e-4
    assert max(errors[60:]) < 0.01  # the turn of the command costs less than the paper's 1 cm


# -- failures -------------------------------------------------------------------------------


def test_injected_infeasibility_decays_and_counts() -> None:
    tracker = MpcTracker(PARAMS)
    xe = np.array([0.02, 0.01, 0.0])
    first = tracker.solve(error_state=xe, ref_twist_body=REF)
    assert first.status is SolveStatus.SOLVED
    tracker.inject_failures(2)
    second = tracker.solve(error_state=xe, ref_twist_body=REF)
    third = tracker.solve(error_state=xe, ref_twist_body=REF)
    for failed in (second, third):
        assert failed.status in (SolveStatus.PRIMAL_INFEASIBLE, SolveStatus.MAX_ITER)
        np.testing.assert_array_equal(failed.du_sequence, 0.0)
    t0 = first.twist_cmd
    assert second.twist_cmd == Twist2D(0.5 * t0.vx_mps, 0.5 * t0.vy_mps, 0.5 * t0.wz_radps)
    assert third.twist_cmd == Twist2D(0.25 * t0.vx_mps, 0.25 * t0.vy_mps, 0.25 * t0.wz_radps)
    # u is the control that the decayed twist represents
    np.testing.assert_allclose(
        third.u, control_from_twist(twist=third.twist_cmd, ref_twist_body=REF, theta_e_rad=0.0)
    )
    assert (tracker.failures, tracker.consecutive_failures) == (2, 2)
    u_prev = tracker.u_prev
    fourth = tracker.solve(error_state=xe, ref_twist_body=REF)  # recovers, cold-started
    assert fourth.status is SolveStatus.SOLVED
    closed = unconstrained_delta_u(condensed_model(PARAMS, REF), error_state=xe, u_prev=u_prev)
    np.testing.assert_allclose(fourth.du_sequence, closed, atol=1e-6)
    assert (tracker.failures, tracker.consecutive_failures) == (2, 0)


def test_max_iter_is_a_failure() -> None:
    tracker = MpcTracker(MpcParams(max_iter=1, check_termination=1))
    result = tracker.solve(error_state=np.array([0.03, 0.0, 0.0]), ref_twist_body=REF)
    assert result.status is SolveStatus.MAX_ITER
    assert result.twist_cmd == Twist2D.zero()  # previous twist (zero) times the decay
    assert tracker.failures == 1


@pytest.mark.parametrize(
    ("xe", "ref"),
    [([math.nan, 0.0, 0.0], REF), ([0.0, 0.0, 0.0], Twist2D(math.inf, 0.0, 0.0))],
)
def test_non_finite_input_fails_without_raising(xe: list[float], ref: Twist2D) -> None:
    tracker = MpcTracker(PARAMS)
    good = tracker.solve(error_state=np.array([0.02, 0.0, 0.0]), ref_twist_body=REF)
    bad = tracker.solve(error_state=np.array(xe), ref_twist_body=ref)
    assert bad.status is SolveStatus.NON_FINITE
    assert bad.twist_cmd.vx_mps == pytest.approx(0.5 * good.twist_cmd.vx_mps, abs=1e-15)
    assert np.all(np.isfinite(bad.u))
    assert tracker.failures == 1


def test_reset_clears_state() -> None:
    tracker = MpcTracker(PARAMS)
    tracker.inject_failures(1)
    tracker.solve(error_state=np.array([0.02, 0.0, 0.0]), ref_twist_body=REF)
    tracker.inject_failures(3)
    tracker.reset()
    assert (tracker.failures, tracker.consecutive_failures) == (0, 0)
    np.testing.assert_array_equal(tracker.u_prev, 0.0)
    result = tracker.solve(error_state=np.array([0.02, 0.0, 0.0]), ref_twist_body=REF)
    assert result.status is SolveStatus.SOLVED  # the pending injections were dropped


def test_wrong_shape_raises() -> None:
    with pytest.raises(ValueError, match=r"\(3,\)"):
        MpcTracker(PARAMS).solve(error_state=np.zeros(2), ref_twist_body=REF)


# -- status and parameters ------------------------------------------------------------------


def test_status_mapping() -> None:
    s = osqp.SolverStatus
    assert SolveStatus.from_osqp(s.OSQP_SOLVED) is SolveStatus.SOLVED
    assert SolveStatus.from_osqp(s.OSQP_SOLVED_INACCURATE) is SolveStatus.SOLVED_INACCURATE
    assert SolveStatus.from_osqp(s.OSQP_MAX_ITER_REACHED) is SolveStatus.MAX_ITER
    assert SolveStatus.from_osqp(s.OSQP_PRIMAL_INFEASIBLE) is SolveStatus.PRIMAL_INFEASIBLE
    assert (
        SolveStatus.from_osqp(s.OSQP_PRIMAL_INFEASIBLE_INACCURATE) is SolveStatus.PRIMAL_INFEASIBLE
    )
    assert SolveStatus.from_osqp(s.OSQP_DUAL_INFEASIBLE) is SolveStatus.DUAL_INFEASIBLE
    assert SolveStatus.from_osqp(s.OSQP_NON_CVX) is SolveStatus.NON_CONVEX
    assert SolveStatus.from_osqp(s.OSQP_TIME_LIMIT_REACHED) is SolveStatus.TIME_LIMIT
    assert SolveStatus.from_osqp(s.OSQP_UNSOLVED) is SolveStatus.OTHER
    assert SolveStatus.from_osqp(12345) is SolveStatus.OTHER
    assert [st_.ok for st_ in SolveStatus].count(True) == 2


def test_paper_defaults() -> None:
    p = MpcParams()
    assert (p.horizon, p.control_horizon, p.q_weight, p.r_weight) == (3, 2, 2000.0, 40.0)
    assert (p.u_max, p.du_max, p.xe_max, p.period_s) == (1.5, 10.0, 10.0, 0.05)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("period_s", 0.0),
        ("q_weight", -1.0),
        ("r_weight", math.nan),
        ("u_max", 0.0),
        ("du_max", math.inf),
        ("xe_max", -2.0),
        ("eps_abs", 0.0),
        ("horizon", 0),
        ("control_horizon", 4),
        ("control_horizon", 0),
        ("max_iter", 0),
        ("check_termination", 0),
        ("failure_decay", 1.5),
        ("failure_decay", -0.1),
    ],
)
def test_params_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        MpcParams(**{field: value})  # type: ignore[arg-type]


def test_inject_rejects_negative() -> None:
    with pytest.raises(ValueError, match="n_ticks"):
        MpcTracker(PARAMS).inject_failures(-1)
