"""Constrained MPC for the reduced-attitude loop with OSQP (condensed, warm-started).

    min_U  sum_{i=1..N-1} x_i' Q x_i + x_N' P x_N + sum_{i=0..N-1} u_i' R u_i      (paper Eq 30-32)
    s.t.   x_{i+1} = Ad x_i + Bd u_i,   lower <= u_i <= upper
The bounds on u come from the rotors' thrust limits as the allocator applies them (the pair shifts its
collective to make room for its differential, so u1's bound is the pair's thrust span; u2 is bounded by the
opposite rotor's own limits).

The tracking cost (paper J1) is the Q term on the deviation from the equilibrium that the desired axis
defines; the terminal cost (J2) uses the Riccati solution P, so the MPC equals the LQI when no limit is
active. Only the linear term and the bounds change between solves: the factorisation is reused. OSQP and
scipy.sparse are imported where a solver is built: an LQI flight controller never imports them.
"""

from __future__ import annotations

import time

import numpy as np


class ReducedAttitudeMPC:
    """Condensed MPC over U = (u_0 .. u_{N-1}); returns u_0 (N, the differential thrust inputs)."""

    def __init__(
        self, Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray, horizon: int
    ) -> None:
        import scipy.sparse as sp

        n, m = Bd.shape
        self.n, self.m, self.N = n, m, horizon
        Phi = np.zeros((horizon * n, n))
        Gamma = np.zeros((horizon * n, horizon * m))
        Ak = np.eye(n)
        powers = [np.eye(n)]
        for _ in range(horizon):
            Ak = Ad @ Ak
            powers.append(Ak)
        for i in range(horizon):
            Phi[i * n : (i + 1) * n] = powers[i + 1]
            for j in range(i + 1):
                Gamma[i * n : (i + 1) * n, j * m : (j + 1) * m] = powers[i - j] @ Bd
        Qbar = sp.block_diag([Q] * (horizon - 1) + [P]).toarray()
        H = Gamma.T @ Qbar @ Gamma + np.kron(np.eye(horizon), R)
        H = 0.5 * (H + H.T)
        self._F = np.ascontiguousarray(Gamma.T @ Qbar @ Phi)  # q = F x0
        self._H = sp.triu(sp.csc_matrix(H), format="csc")
        self._fallback_K = None
        self._lower = np.empty(horizon * m)  # bounds of all stages, (N m,), and a (N, m) view of them
        self._upper = np.empty(horizon * m)
        self._lower_stages = self._lower.reshape(horizon, m)
        self._upper_stages = self._upper.reshape(horizon, m)
        self.reset()

    def reset(self) -> None:
        """A fresh solver: no warm start, no statistics (so every flight is reproducible on its own)."""
        import osqp
        import scipy.sparse as sp

        n_var = self.N * self.m
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=self._H,
            q=np.zeros(n_var),
            A=sp.eye(n_var, format="csc"),
            l=-np.ones(n_var),
            u=np.ones(n_var),
            warm_starting=True,
            polishing=False,
            verbose=False,
            eps_abs=1e-5,
            eps_rel=1e-5,
            max_iter=200,
            check_termination=10,
        )
        self.solve_times_s: list[float] = []
        self.failures = 0

    def set_fallback(self, K: np.ndarray) -> None:
        """Gain used if OSQP does not return a solution (u = -K x, clipped by the caller)."""
        self._fallback_K = K

    def solve(self, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """u_0 (N) for state x0; lower/upper: (n_u,) bounds on u (N), held over the horizon."""
        started = time.perf_counter()
        q = self._F @ x0
        self._lower_stages[:] = lower  # the bounds held over the horizon (np.tile costs ~20 us)
        self._upper_stages[:] = upper
        self.solver.update(q=q, l=self._lower, u=self._upper)
        res = self.solver.solve(raise_error=False)
        self.solve_times_s.append(time.perf_counter() - started)
        x = res.x
        if x is None or not np.all(np.isfinite(x[: self.m])) or res.info.status_val not in (1, 2):
            self.failures += 1
            if self._fallback_K is not None:
                return -self._fallback_K @ x0
            return np.zeros(self.m)
        return np.asarray(x[: self.m])
