"""Linear MPC tracker on the paper's error model (Sec. IV, eqs 7-27), solved with OSQP.

Error model (eqs 9, 10, 16). With the robot pose X = [x, y, heading] and the reference X_r,

    X_e = R(heading) (X_r - X),   R(t) = [[cos t, sin t, 0], [-sin t, cos t, 0], [0, 0, 1]]
    u   = [v_xr cos(theta_e) - v_x,  v_yr cos(theta_e) - v_y,  w_r - w]
    X_e(k+1) = A X_e(k) + B u(k),  A = [[1, T w_r, -T v_yr], [-T w_r, 1, T v_xr], [0, 0, 1]],
                                   B = T I

where [v_xr, v_yr, w_r] is the reference velocity in the reference's frame and [v_x, v_y, w]
the robot's body twist. (The paper's second entry of u reads v_yr cos theta_e - v_y.)

Condensed prediction. The decision variable is dU = [du(k), ..., du(k+Psi-1)] (3 Psi,), with
u(k+i) = u(k-1) + du(k) + ... + du(k+i) for i < Psi and u held at u(k+Psi-1) afterwards. The
predicted errors X = [X_e(k+1), ..., X_e(k+Phi)] (3 Phi,) are exactly

    X = F_x X_e(k) + F_u u(k-1) + Theta dU,
    F_x block i = A^(i+1),  F_u block i = T C_i,  Theta block (i, m) = T C_(i-m) for m <= i,

with C_n = I + A + ... + A^n. (Eq. 23 prints B in every block of Theta; the powers of A are
the exact form, as the notes prescribe.) The cost of eq. 17,

    sum_{i=1..Phi} X_e' Q X_e + sum_{i=0..Psi-1} du' R du,  Q = q I, R = r I,

becomes 1/2 dU' H dU + f' dU with H = 2 (Theta' Q Theta + R) and f = 2 Theta' Q (F_x X_e +
F_u u(k-1)). Constraints: |du| <= du_max, |u(k+i)| <= u_max for i < Psi, and
|X_e(k+i)| <= xe_max for i = 1..Phi (eqs 25, 27, written cleanly; the printed eqs 26-27 carry
an extra block from a slack formulation).

The OSQP problem is built once with a fixed sparsity pattern; each tick updates q, l and u,
and P / A values when the reference velocity (hence A) changed, then warm-starts.
"""

from __future__ import annotations

import enum
import math
import time
import types
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from core.angles import wrap
from core.params import Ref, check_params, param
from core.types import Pose2D, Twist2D

N_STATE = 3  # [x_e, y_e, theta_e]
N_INPUT = 3  # u, one entry per state


@dataclass(frozen=True, slots=True)
class MpcParams:
    """MPC tuning; the defaults are the paper's (T is not given: 0.05 s fits its figures).

    The OSQP tolerances default to 1e-7, tight enough for the solution to match the closed
    form of the unconstrained problem (tests/core/test_mpc.py).
    """

    period_s: float = param(0.05, ge=0.001, le=1.0, unit="s", doc="T, the model's time step")
    horizon: int = param(3, ge=1, le=100, unit="steps", doc="Phi, the prediction horizon")
    control_horizon: int = param(2, ge=1, le=Ref("horizon"), unit="steps", doc="Psi, free du's")
    q_weight: float = param(2000.0, ge=1e-6, le=1e6, doc="Lambda_Q = q I, the state weight")
    r_weight: float = param(40.0, ge=1e-6, le=1e6, doc="Lambda_R = r I, the increment weight")
    # u_max, du_max and xe_max bound each entry: m/s, m/s, rad/s for u; m, m, rad for X_e.
    u_max: float = param(1.5, gt=0.0, le=10.0, doc="|u| bound")
    du_max: float = param(10.0, gt=0.0, le=100.0, doc="|du| bound per step")
    xe_max: float = param(10.0, gt=0.0, le=100.0, doc="|X_e| bound on the predicted states")
    max_iter: int = param(200, ge=1, le=100000, doc="OSQP iterations per solve")
    eps_abs: float = param(1e-7, ge=1e-12, le=1.0, doc="OSQP absolute tolerance")
    eps_rel: float = param(1e-7, ge=1e-12, le=1.0, doc="OSQP relative tolerance")
    check_termination: int = param(5, ge=1, le=10000, doc="OSQP convergence check interval")
    failure_decay: float = param(0.5, ge=0.0, le=1.0, doc="failed solve: previous twist * decay")

    def __post_init__(self) -> None:
        check_params(self)


class SolveStatus(enum.Enum):
    """Outcome of one tick's QP, mapped from OSQP's status values."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved inaccurate"
    MAX_ITER = "maximum iterations reached"
    PRIMAL_INFEASIBLE = "primal infeasible"
    DUAL_INFEASIBLE = "dual infeasible"
    NON_CONVEX = "non-convex"
    TIME_LIMIT = "time limit reached"
    NON_FINITE = "non-finite input or solution"
    OTHER = "other OSQP status"

    @property
    def ok(self) -> bool:
        """True when the solution is used (SOLVED or SOLVED_INACCURATE)."""
        return self in (SolveStatus.SOLVED, SolveStatus.SOLVED_INACCURATE)

    @staticmethod
    def from_osqp(status_val: int) -> SolveStatus:
        return _OSQP_STATUS.get(int(status_val), SolveStatus.OTHER)


_S = osqp.SolverStatus
_OSQP_STATUS: Mapping[int, SolveStatus] = types.MappingProxyType(
    {
        int(_S.OSQP_SOLVED): SolveStatus.SOLVED,
        int(_S.OSQP_SOLVED_INACCURATE): SolveStatus.SOLVED_INACCURATE,
        int(_S.OSQP_MAX_ITER_REACHED): SolveStatus.MAX_ITER,
        int(_S.OSQP_PRIMAL_INFEASIBLE): SolveStatus.PRIMAL_INFEASIBLE,
        int(_S.OSQP_PRIMAL_INFEASIBLE_INACCURATE): SolveStatus.PRIMAL_INFEASIBLE,
        int(_S.OSQP_DUAL_INFEASIBLE): SolveStatus.DUAL_INFEASIBLE,
        int(_S.OSQP_DUAL_INFEASIBLE_INACCURATE): SolveStatus.DUAL_INFEASIBLE,
        int(_S.OSQP_TIME_LIMIT_REACHED): SolveStatus.TIME_LIMIT,
        int(_S.OSQP_NON_CVX): SolveStatus.NON_CONVEX,
    }
)
del _S


# ---------------------------------------------------------------------------------------------
# Pure maths: the error model and the condensed problem (single source for solver and tests)


def error_state(*, reference: Pose2D, actual: Pose2D) -> NDArray[np.float64]:
    """Eq. 9: X_e = R(heading) (X_r - X), (3,) float64 [x_e_m, y_e_m, theta_e_rad].

    The position error is expressed in the robot's frame; theta_e is wrapped to (-pi, pi].
    """
    c, s = math.cos(actual.heading_rad), math.sin(actual.heading_rad)
    dx, dy = reference.x_m - actual.x_m, reference.y_m - actual.y_m
    return np.array(
        [c * dx + s * dy, -s * dx + c * dy, wrap(reference.heading_rad - actual.heading_rad)]
    )


def error_dynamics(
    *, period_s: float, ref_twist_body: Twist2D
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 16: the (3, 3) A and (3, 3) B of X_e(k+1) = A X_e(k) + B u(k)."""
    t = period_s
    vxr, vyr, wr = ref_twist_body.vx_mps, ref_twist_body.vy_mps, ref_twist_body.wz_radps
    a = np.array([[1.0, t * wr, -t * vyr], [-t * wr, 1.0, t * vxr], [0.0, 0.0, 1.0]])
    return a, t * np.eye(N_STATE)


def twist_from_control(*, u: ArrayLike, ref_twist_body: Twist2D, theta_e_rad: float) -> Twist2D:
    """Invert the definition of u: v_x = v_xr cos(theta_e) - u_1, v_y = v_yr cos(theta_e) - u_2,
    w = w_r - u_3. u: (3,)."""
    u1, u2, u3 = (float(x) for x in np.asarray(u, dtype=np.float64))
    c = math.cos(theta_e_rad)
    return Twist2D(
        vx_mps=ref_twist_body.vx_mps * c - u1,
        vy_mps=ref_twist_body.vy_mps * c - u2,
        wz_radps=ref_twist_body.wz_radps - u3,
    )


def control_from_twist(
    *, twist: Twist2D, ref_twist_body: Twist2D, theta_e_rad: float
) -> NDArray[np.float64]:
    """The u (3,) that a body twist represents against a reference (definition after eq. 10)."""
    c = math.cos(theta_e_rad)
    return np.array(
        [
            ref_twist_body.vx_mps * c - twist.vx_mps,
            ref_twist_body.vy_mps * c - twist.vy_mps,
            ref_twist_body.wz_radps - twist.wz_radps,
        ]
    )


@dataclass(frozen=True, slots=True, eq=False)
class CondensedModel:
    """The condensed MPC problem for one reference velocity (shapes with Phi, Psi of params).

    a_matrix: (3, 3) eq. 16's A. free_state: (3 Phi, 3), block i = A^(i+1). free_input:
    (3 Phi, 3), block i = T C_i. theta: (3 Phi, 3 Psi). hessian: (3 Psi, 3 Psi) H.
    grad_state / grad_input: (3 Psi, 3), f = grad_state @ X_e + grad_input @ u_prev.
    """

    params: MpcParams
    a_matrix: NDArray[np.float64]
    free_state: NDArray[np.float64]
    free_input: NDArray[np.float64]
    theta: NDArray[np.float64]
    hessian: NDArray[np.float64]
    grad_state: NDArray[np.float64]
    grad_input: NDArray[np.float64]

    def free_response(
        self, *, error_state: NDArray[np.float64], u_prev: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(3 Phi,) the predicted errors with dU = 0 (u held at u_prev)."""
        return self.free_state @ error_state + self.free_input @ u_prev

    def gradient(
        self, *, error_state: NDArray[np.float64], u_prev: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(3 Psi,) the linear cost term f."""
        return self.grad_state @ error_state + self.grad_input @ u_prev

    def predict(
        self,
        *,
        error_state: NDArray[np.float64],
        u_prev: NDArray[np.float64],
        delta_u: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """(Phi, 3) predicted errors X_e(k+1..k+Phi) for dU given as (Psi, 3) or (3 Psi,)."""
        x = self.free_response(error_state=error_state, u_prev=u_prev)
        x = x + self.theta @ np.asarray(delta_u, dtype=np.float64).reshape(-1)
        return x.reshape(self.params.horizon, N_STATE)


def cumulative_matrix(control_horizon: int) -> NDArray[np.float64]:
    """(3 Psi, 3 Psi) the paper's I~: identity blocks on and below the block diagonal, so that
    [u(k), ..., u(k+Psi-1)] = tile(u(k-1)) + I~ dU."""
    lower = np.tril(np.ones((control_horizon, control_horizon)))
    return np.asarray(np.kron(lower, np.eye(N_INPUT)), dtype=np.float64)


class CondensedBuilder:
    """Builds `CondensedModel`s for one `MpcParams`; the placement table is made once.

    Every condensed matrix is made of two kinds of 3 x 3 block: the powers A^p and the sums
    T C_n. Eq. 16's A has the form [[1, e, -g], [-e, 1, h], [0, 0, 1]] (e = T w_r, g = T v_yr,
    h = T v_xr), and so has every power: A^p = [[c, s, a], [-s, c, b], [0, 0, 1]] with

        c' = c - s e,  s' = c e + s,  a' = a - c g + s h,  b' = b + s g + c h   (A^(p+1) = A^p A)

    so a tick computes 4 Phi scalars and places them with one gather into
    [Theta | F_x | F_u] (3 Phi, 3 Psi + 6). Theta is block Toeplitz: block (i, m) is T C_(i-m)
    for m <= i and zero above. This keeps a rebuild (the reference speed changes every tick)
    at a few numpy calls; tests check it against matrix powers and step-by-step simulation.
    """

    def __init__(self, params: MpcParams) -> None:
        self.params = params
        phi, psi = params.horizon, params.control_horizon
        # Block numbers in the value vector: 0..Phi-1 = A^1..A^Phi, Phi..2Phi-1 = T C_0..,
        # 2 Phi = zero. Column blocks of the gathered matrix: Psi of Theta, then F_x, then F_u.
        rows = np.arange(phi)
        lag = np.subtract.outer(rows, np.arange(psi))
        block = np.empty((phi, psi + 2), dtype=np.intp)
        block[:, :psi] = np.where(lag >= 0, phi + lag, 2 * phi)
        block[:, psi] = rows
        block[:, psi + 1] = phi + rows
        within = 3 * np.arange(N_STATE)[:, None] + np.arange(N_INPUT)[None, :]  # (3, 3)
        index = 9 * block[:, None, :, None] + within[None, :, None, :]  # (Phi, 3, Psi+2, 3)
        self._gather = index.reshape(phi * N_STATE, (psi + 2) * N_INPUT)
        self._zero_block = [0.0] * 9
        self._r_block = 2.0 * params.r_weight * np.eye(psi * N_INPUT)
        self.cumulative = cumulative_matrix(psi)

    def build(self, ref_twist_body: Twist2D) -> CondensedModel:
        """The exact condensed prediction and cost for one reference velocity."""
        p = self.params
        phi, t, n = p.horizon, p.period_s, p.control_horizon * N_INPUT
        e, g, h = t * ref_twist_body.wz_radps, t * ref_twist_body.vy_mps, t * ref_twist_body.vx_mps
        c, s, a, b = 1.0, 0.0, 0.0, 0.0  # A^0
        sc = ss = sa = sb = 0.0  # C_k = A^0 + ... + A^k
        powers: list[float] = []
        sums: list[float] = []
        for k in range(phi):
            sc, ss, sa, sb = sc + c, ss + s, sa + a, sb + b
            sums += (t * sc, t * ss, t * sa, -t * ss, t * sc, t * sb, 0.0, 0.0, t * (k + 1))
            c, s, a, b = c - s * e, c * e + s, a - c * g + s * h, b + s * g + c * h
            powers += (c, s, a, -s, c, b, 0.0, 0.0, 1.0)
        values = np.array(powers + sums + self._zero_block)
        gathered = values[self._gather]  # [Theta | F_x | F_u]
        theta = gathered[:, :n]
        # One product for the Hessian and both gradient maps: 2 Theta' Q [Theta | F_x | F_u].
        stacked = (2.0 * p.q_weight) * (theta.T @ gathered)
        return CondensedModel(
            params=p,
            a_matrix=values[:9].reshape(N_STATE, N_STATE),
            free_state=gathered[:, n : n + N_STATE],
            free_input=gathered[:, n + N_STATE :],
            theta=theta,
            hessian=stacked[:, :n] + self._r_block,
            grad_state=stacked[:, n : n + N_STATE],
            grad_input=stacked[:, n + N_STATE :],
        )


def condensed_model(params: MpcParams, ref_twist_body: Twist2D) -> CondensedModel:
    """Convenience: `CondensedBuilder(params).build(ref_twist_body)`."""
    return CondensedBuilder(params).build(ref_twist_body)


def unconstrained_delta_u(
    model: CondensedModel, *, error_state: NDArray[np.float64], u_prev: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Closed-form minimiser of the condensed cost without constraints: (Psi, 3) dU = -H^-1 f.

    error_state: (3,) X_e(k); u_prev: (3,) u(k-1).
    """
    f = model.gradient(error_state=error_state, u_prev=u_prev)
    du = np.asarray(np.linalg.solve(model.hessian, -f), dtype=np.float64)
    return du.reshape(model.params.control_horizon, N_INPUT)


# ---------------------------------------------------------------------------------------------
# The stateful tracker


@dataclass(frozen=True, slots=True, eq=False)
class MpcResult:
    """One tick of the tracker.

    u: (3,) the applied control u(k) (on a failure, the u that the decayed twist represents).
    twist_cmd: the body twist to send. du_sequence: (Psi, 3), the optimal increments (zeros on a
    failure: there is no plan). solve_time_s: wall time of update + solve. iterations: OSQP's.
    """

    u: NDArray[np.float64]
    twist_cmd: Twist2D
    status: SolveStatus
    solve_time_s: float
    iterations: int
    du_sequence: NDArray[np.float64]


def _upper_triangle_pattern(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Row and column indices (CSC order) and indptr of a full upper triangle of n x n."""
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    return rows, cols, indptr


def _constraint_mask(params: MpcParams) -> NDArray[np.bool_]:
    """(3 Psi + 3 Psi + 3 Phi, 3 Psi) structural non-zeros of [I; I~; Theta].

    Theta's blocks T C_n have the structure of powers of A: the last row is [0, 0, 1].
    """
    phi, psi = params.horizon, params.control_horizon
    n = psi * N_INPUT
    block = np.ones((N_STATE, N_INPUT), dtype=bool)
    block[2, :2] = False
    theta_mask = np.zeros((phi * N_STATE, n), dtype=bool)
    for i in range(phi):
        for m in range(min(i, psi - 1) + 1):
            theta_mask[3 * i : 3 * i + 3, 3 * m : 3 * m + 3] = block
    cum_mask = cumulative_matrix(psi).astype(bool)
    return np.vstack([np.eye(n, dtype=bool), cum_mask, theta_mask])


def osqp_settings(params: MpcParams) -> dict[str, float | int | bool]:
    """The OSQP settings of the tracker's problem (setup keyword arguments)."""
    return {
        "eps_abs": params.eps_abs,
        "eps_rel": params.eps_rel,
        "max_iter": params.max_iter,
        "check_termination": params.check_termination,
        "warm_starting": True,
        "polishing": False,
        "verbose": False,
    }


class MpcTracker:
    """Solves the condensed QP once per tick; never raises on a solver failure.

    On a failed tick (status not ok, or a non-finite input or output) the returned twist is the
    previously returned twist times `failure_decay`, `failures` increments, and the next solve
    starts cold. `inject_failures(n)` is the fault-injection seam: it makes the next n ticks
    genuinely infeasible (conflicting bounds handed to OSQP) so that the fault path can be
    exercised end to end.
    """

    def __init__(self, params: MpcParams) -> None:
        self._params = params
        phi, psi = params.horizon, params.control_horizon
        self._n = n = psi * N_INPUT
        self._m = m = 2 * n + phi * N_STATE

        # Fixed sparsity patterns and gather indices, built once.
        self._builder = CondensedBuilder(params)
        self._p_rows, self._p_cols, p_indptr = _upper_triangle_pattern(n)
        mask = _constraint_mask(params)
        self._a_cols, self._a_rows = np.nonzero(mask.T)  # column-major = CSC order
        a_indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
        self._p_pattern = (p_indptr, self._p_rows)
        self._a_pattern = (a_indptr, self._a_rows)
        self._a_dense = np.zeros((m, n))
        self._a_dense[:n] = np.eye(n)
        self._a_dense[n : 2 * n] = self._builder.cumulative

        # Preallocated bound vectors; the du rows are constant.
        self._lower = np.empty(m)
        self._upper = np.empty(m)
        self._lower[:n] = -params.du_max
        self._upper[:n] = params.du_max
        self._lower_u = self._lower[n : 2 * n].reshape(psi, N_INPUT)
        self._upper_u = self._upper[n : 2 * n].reshape(psi, N_INPUT)
        self._lower_x = self._lower[2 * n :]
        self._upper_x = self._upper[2 * n :]
        self._no_du_sequence = np.zeros((psi, N_INPUT))

        self._model_key: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._model = self._builder.build(Twist2D.zero())
        self._px = np.empty(self._p_rows.shape[0])
        self._ax = np.empty(self._a_rows.shape[0])
        self._load_model(self._model)
        self._fill_bounds(np.zeros(phi * N_STATE), np.zeros(N_INPUT))
        self._solver = osqp.OSQP()
        p_mat, a_mat = self.qp_matrices()
        self._solver.setup(
            p_mat, np.zeros(n), a_mat, self._lower, self._upper, **osqp_settings(params)
        )

        self.reset()
        self._cold_start = False  # nothing to forget yet: the first solve starts from zero

    # -- public ---------------------------------------------------------------------------------

    @property
    def params(self) -> MpcParams:
        return self._params

    @property
    def failures(self) -> int:
        """Failed ticks since construction or the last `reset`."""
        return self._failures

    @property
    def consecutive_failures(self) -> int:
        """Failed ticks in a row up to the latest one (0 after a successful tick)."""
        return self._consecutive_failures

    @property
    def u_prev(self) -> NDArray[np.float64]:
        """(3,) copy of u(k-1), the control applied on the previous tick."""
        return self._u_prev.copy()

    def qp_matrices(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """Copies of the P (upper triangle, 3 Psi x 3 Psi) and A (3 Psi + 3 Psi + 3 Phi rows)
        in the fixed sparsity pattern handed to OSQP, for the latest reference velocity."""
        n, m = self._n, self._m
        p_mat = sp.csc_matrix((self._px.copy(), self._p_pattern[1], self._p_pattern[0]), (n, n))
        a_mat = sp.csc_matrix((self._ax.copy(), self._a_pattern[1], self._a_pattern[0]), (m, n))
        return p_mat, a_mat

    def reset(self) -> None:
        """Forget u(k-1), the previous twist, counters, injected faults and the warm start."""
        self._u_prev = np.zeros(N_INPUT)
        self._twist_prev = Twist2D.zero()
        self._failures = 0
        self._consecutive_failures = 0
        self._injected = 0
        self._cold_start = True

    def inject_failures(self, n_ticks: int) -> None:
        """Fault injection: make the next n_ticks solves infeasible (tests of the fault path)."""
        if n_ticks < 0:
            raise ValueError(f"n_ticks={n_ticks!r}: must be >= 0")
        self._injected = n_ticks

    def solve(
        self,
        *,
        error_state: ArrayLike,
        ref_twist_body: Twist2D,
        theta_e_rad: float | None = None,
    ) -> MpcResult:
        """One tick: X_e(k) (3,) [m, m, rad] and the reference twist in its own frame -> command.

        theta_e_rad defaults to error_state[2]; it only enters the map from u to the twist.
        """
        t0 = time.perf_counter()
        xe = np.asarray(error_state, dtype=np.float64)
        if xe.shape != (N_STATE,):
            raise ValueError(f"error_state has shape {xe.shape}: expected (3,)")
        th_e = float(xe[2]) if theta_e_rad is None else float(theta_e_rad)
        ref = ref_twist_body
        key = (ref.vx_mps, ref.vy_mps, ref.wz_radps)
        if not all(map(math.isfinite, (*xe.tolist(), th_e, *key))):
            return self._fail(SolveStatus.NON_FINITE, 0, ref, th_e, t0)

        model_changed = key != self._model_key
        if model_changed:
            self._model = self._builder.build(ref)
            self._model_key = key
            self._load_model(self._model)
        model, u_prev, p = self._model, self._u_prev, self._params
        q = model.grad_state @ xe + model.grad_input @ u_prev
        free = model.free_state @ xe + model.free_input @ u_prev
        n = self._n
        lo, hi = self._lower, self._upper
        self._fill_bounds(free, u_prev)
        injected = self._injected > 0
        if injected:
            # du(k) pinned above what |u(k)| <= u_max allows: a genuinely infeasible QP.
            self._injected -= 1
            pin = 2.0 * p.u_max + 1.0
            lo[:n] = pin
            hi[:n] = pin

        solver = self._solver
        if model_changed:
            solver.update(Px=self._px, Ax=self._ax)
        solver.update(q=q, l=lo, u=hi)
        if self._cold_start:
            solver.warm_start(x=np.zeros(n), y=np.zeros(self._m))
            self._cold_start = False
        result = solver.solve(raise_error=False)
        status_val, iterations = int(result.info.status_val), int(result.info.iter)
        x = np.array(result.x)
        if injected:
            lo[:n] = -p.du_max
            hi[:n] = p.du_max

        status = SolveStatus.from_osqp(status_val)
        if status.ok and not np.isfinite(x).all():
            status = SolveStatus.NON_FINITE
        if not status.ok:
            return self._fail(status, iterations, ref, th_e, t0)

        du = x.reshape(p.control_horizon, N_INPUT)
        u = u_prev + du[0]
        # twist_from_control, inlined (the same arithmetic without the argument conversions)
        u1, u2, u3 = u.tolist()
        c = math.cos(th_e)
        twist = Twist2D(ref.vx_mps * c - u1, ref.vy_mps * c - u2, ref.wz_radps - u3)
        self._consecutive_failures = 0
        return self._finish(u, twist, status, iterations, du, t0)

    # -- internals ------------------------------------------------------------------------------

    def _fill_bounds(self, free: NDArray[np.float64], u_prev: NDArray[np.float64]) -> None:
        """Write the input and state rows of l / u for the free response (3 Phi,) and u(k-1).

        Writes through views made once in __init__ (the rows of l / u stay in place for OSQP).
        """
        p = self._params
        np.subtract(-p.u_max, u_prev, out=self._lower_u)  # broadcast over the Psi blocks
        np.subtract(p.u_max, u_prev, out=self._upper_u)
        np.subtract(-p.xe_max, free, out=self._lower_x)
        np.subtract(p.xe_max, free, out=self._upper_x)

    def _load_model(self, model: CondensedModel) -> None:
        """Write the model's values into the fixed-pattern Px / Ax vectors."""
        self._a_dense[2 * self._n :] = model.theta
        self._px[:] = model.hessian[self._p_rows, self._p_cols]
        self._ax[:] = self._a_dense[self._a_rows, self._a_cols]

    def _fail(
        self, status: SolveStatus, iterations: int, ref: Twist2D, theta_e_rad: float, t0: float
    ) -> MpcResult:
        decay = self._params.failure_decay
        prev = self._twist_prev
        twist = Twist2D(decay * prev.vx_mps, decay * prev.vy_mps, decay * prev.wz_radps)
        c = theta_e_rad if math.isfinite(theta_e_rad) else 0.0
        u = control_from_twist(twist=twist, ref_twist_body=ref, theta_e_rad=c)
        if not np.all(np.isfinite(u)):
            u = np.zeros(N_INPUT)
        self._failures += 1
        self._consecutive_failures += 1
        self._cold_start = True
        return self._finish(u, twist, status, iterations, self._no_du_sequence.copy(), t0)

    def _finish(
        self,
        u: NDArray[np.float64],
        twist: Twist2D,
        status: SolveStatus,
        iterations: int,
        du: NDArray[np.float64],
        t0: float,
    ) -> MpcResult:
        """Remember u and the twist as the previous tick's, and return the result."""
        self._u_prev = u
        self._twist_prev = twist
        return MpcResult(
            u=u,
            twist_cmd=twist,
            status=status,
            solve_time_s=time.perf_counter() - t0,
            iterations=iterations,
            du_sequence=du,
        )
