"""The MPC side by side on one sequence of problems.

The project's tracker (OSQP built once, updated, warm-started); a fresh OSQP problem set up on
every tick (`FreshOsqpMpc`); cvxpy re-solving a parametrised problem every tick (`CvxpyMpc`,
the `bench` extra; skipped when cvxpy is missing); the closed-form unconstrained minimiser (the
floor). All four solve the same condensed QP of core.mpc.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from app.bench.stats import stats_us
from app.config import Config
from core.mpc import (
    N_INPUT,
    CondensedBuilder,
    MpcParams,
    MpcTracker,
    SolveStatus,
    osqp_settings,
    unconstrained_delta_u,
)
from core.types import Twist2D


def _mpc_problems(n: int, seed: int = 0) -> list[tuple[np.ndarray, Twist2D]]:
    """A tracking sequence: small position errors, a reference speed and direction that change
    every tick (so the condensed model is rebuilt every tick, as in a run)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        err = rng.normal(0.0, 0.005, 3)
        err[2] = 0.0
        v = 0.1 + 0.05 * math.sin(k / 30)
        out.append((err, Twist2D(v * math.cos(k / 50), v * math.sin(k / 50), 0.0)))
    return out


class CvxpyMpc:
    """The same condensed QP written in cvxpy with parameters (DPP: compiled once, re-solved
    each tick): min q |free + Theta dU|^2 + r |dU|^2 with the project's three bound sets."""

    def __init__(self, params: MpcParams) -> None:
        import cvxpy as cp

        n = 3 * params.control_horizon
        rows = 3 * params.horizon
        self.du = cp.Variable(n)
        self.theta = cp.Parameter((rows, n))
        self.free = cp.Parameter(rows)
        self.u_tiled = cp.Parameter(n)
        cumulative = CondensedBuilder(params).cumulative
        x = self.free + self.theta @ self.du
        objective = params.q_weight * cp.sum_squares(x) + params.r_weight * cp.sum_squares(self.du)
        constraints = [
            cp.abs(self.du) <= params.du_max,
            cp.abs(self.u_tiled + cumulative @ self.du) <= params.u_max,
            cp.abs(x) <= params.xe_max,
        ]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        installed = cp.installed_solvers()
        self.solver = "CLARABEL" if "CLARABEL" in installed else "OSQP"
        self.params = params

    def solve(self, *, theta: np.ndarray, free: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        self.theta.value = theta
        self.free.value = free
        self.u_tiled.value = np.tile(u_prev, self.params.control_horizon)
        if self.solver == "CLARABEL":
            self.problem.solve(solver=self.solver, tol_gap_abs=1e-10, tol_gap_rel=1e-10)
        else:
            self.problem.solve(solver=self.solver, eps_abs=1e-9, eps_rel=1e-9, max_iter=20000)
        value = self.du.value
        if value is None:
            raise RuntimeError(f"cvxpy: {self.problem.status}")
        return np.asarray(value, dtype=np.float64)


class FreshOsqpMpc:
    """The tracker's QP set up from scratch on every tick through OSQP's public API: the
    condensed model, P (upper triangle of H), A = [I; I~; Theta] and the bounds are built, and a
    new solver is set up and solved cold, with the tracker's settings."""

    def __init__(self, params: MpcParams) -> None:
        self.params = params
        self._builder = CondensedBuilder(params)
        n = N_INPUT * params.control_horizon
        self._a_inputs = np.vstack([np.eye(n), self._builder.cumulative])  # [I; I~]
        self._settings = osqp_settings(params)

    def solve(
        self, *, error_state: np.ndarray, ref_twist_body: Twist2D, u_prev: np.ndarray
    ) -> np.ndarray:
        """dU (3 Psi,) of one tick: X_e(k) (3,), the reference twist and u(k-1) (3,)."""
        p = self.params
        model = self._builder.build(ref_twist_body)
        q = model.gradient(error_state=error_state, u_prev=u_prev)
        free = model.free_response(error_state=error_state, u_prev=u_prev)
        u_tiled = np.tile(u_prev, p.control_horizon)
        du_bound = np.full(q.shape[0], p.du_max)
        lower = np.concatenate([-du_bound, -p.u_max - u_tiled, -p.xe_max - free])
        upper = np.concatenate([du_bound, p.u_max - u_tiled, p.xe_max - free])
        solver = osqp.OSQP()
        solver.setup(
            sp.csc_matrix(np.triu(model.hessian)),
            q,
            sp.csc_matrix(np.vstack([self._a_inputs, model.theta])),
            lower,
            upper,
            **self._settings,
        )
        result = solver.solve(raise_error=False)
        status = SolveStatus.from_osqp(result.info.status_val)
        if not status.ok:
            raise RuntimeError(f"fresh OSQP problem: {status.value}")
        return np.array(result.x, dtype=np.float64)


def bench_mpc(config: Config, *, n_solves: int) -> dict[str, float]:
    """MPC update + solve of the project's tracker (microseconds)."""
    mpc = MpcTracker(config.mpc)
    times: list[float] = []
    for k, (err, ref) in enumerate(_mpc_problems(n_solves + 20)):
        res = mpc.solve(error_state=err, ref_twist_body=ref, theta_e_rad=0.0)
        if k >= 20:
            times.append(res.solve_time_s)
    return stats_us(times)


def bench_mpc_variants(params: MpcParams, *, n_solves: int, n_cvxpy: int) -> dict[str, Any]:
    """The four MPC variants on one sequence of problems.

    The project's tracker runs the sequence; before each of its solves the inputs (X_e, the
    reference twist, u(k-1)) are recorded, and the other variants solve exactly those problems.
    Times include the per-tick model build where a variant needs it. Returns times (us), the
    ratios to the project's median and the largest |dU| difference to the project's answer.
    """
    warmup = 20
    problems = _mpc_problems(n_solves + warmup)
    project = MpcTracker(params)
    fresh = FreshOsqpMpc(params)
    builder = CondensedBuilder(params)
    clock = time.perf_counter
    t_project: list[float] = []
    t_rebuild: list[float] = []
    t_closed: list[float] = []
    recorded: list[tuple[np.ndarray, Twist2D, np.ndarray, np.ndarray]] = []
    diff_rebuild = diff_closed = 0.0
    for k, (err, ref) in enumerate(problems):
        u_prev = project.u_prev
        res = project.solve(error_state=err, ref_twist_body=ref, theta_e_rad=0.0)
        t0 = clock()
        du_fresh = fresh.solve(error_state=err, ref_twist_body=ref, u_prev=u_prev)
        t1 = clock()
        model = builder.build(ref)
        du_cf = unconstrained_delta_u(model, error_state=err, u_prev=u_prev)
        t2 = clock()
        if k < warmup:
            continue
        t_project.append(res.solve_time_s)
        t_rebuild.append(t1 - t0)
        t_closed.append(t2 - t1)
        du = res.du_sequence.reshape(-1)
        diff_rebuild = max(diff_rebuild, float(np.max(np.abs(du_fresh - du))))
        diff_closed = max(diff_closed, float(np.max(np.abs(du_cf.reshape(-1) - du))))
        recorded.append((err, ref, u_prev, res.du_sequence.reshape(-1)))
    out: dict[str, Any] = {
        "project": stats_us(t_project),
        "rebuild": stats_us(t_rebuild),
        "closed_form": stats_us(t_closed),
        "cvxpy": None,
        "diff": {"rebuild": diff_rebuild, "closed_form": diff_closed, "cvxpy": None},
        "cvxpy_solver": None,
    }
    try:
        cvx = CvxpyMpc(params)
    except ImportError:
        cvx = None
    if cvx is not None:
        t_cvx: list[float] = []
        diff_cvx = 0.0
        step = max(1, len(recorded) // max(1, n_cvxpy))
        for err, ref, u_prev, du in recorded[::step][:n_cvxpy]:
            t0 = clock()
            model = builder.build(ref)
            free = model.free_response(error_state=err, u_prev=u_prev)
            x = cvx.solve(theta=model.theta, free=free, u_prev=u_prev)
            t_cvx.append(clock() - t0)
            diff_cvx = max(diff_cvx, float(np.max(np.abs(x - du))))
        out["cvxpy"] = stats_us(t_cvx[1:] if len(t_cvx) > 1 else t_cvx)  # first: compilation
        out["diff"]["cvxpy"] = diff_cvx
        out["cvxpy_solver"] = cvx.solver
    return out
