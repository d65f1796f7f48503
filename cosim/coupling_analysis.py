"""What the coupling loop can achieve, from the Jacobian of its operator at the fixed point.

The loop iterates x -> H(x) = S(F(x)) (fluid, then gel) on the interface profile. Near the fixed point H is
affine, H(x) = h0 + J (x - xs), and the gel force is f0 + g . (x - xs). On that model this module replays an
accelerator with the loop's own convergence test (``replay``) and computes the minimal-residual iterates
(``minimal_residual_iterates``): the k-th iterate of every secant accelerator (IQN-ILS, IQN-IMVJ without a
prior, Anderson) lies in x0 + K_k(J - I, r0), the Krylov space that GMRES searches, and the minimal-residual
iterate has the smallest interface residual there. ``scripts/coupling_spectrum.py`` measures J by finite
differences of real coupling iterations (docs/coupling.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .coupling import Accelerator

__all__ = ["AffineCoupling", "replay", "minimal_residual_iterates", "converged_at"]


@dataclass
class AffineCoupling:
    """H(x) = h0 + J (x - xs); gel force f0 + g . (x - xs); ``ref`` is the unloaded interface."""

    J: np.ndarray
    h0: np.ndarray
    xs: np.ndarray
    ref: np.ndarray
    g: np.ndarray
    f0: float

    def H(self, x: np.ndarray) -> np.ndarray:
        return self.h0 + self.J @ (x - self.xs)

    def force(self, x: np.ndarray) -> float:
        return self.f0 + float(self.g @ (x - self.xs))

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of J (of the linearised coupling operator), largest modulus first."""
        ev = np.linalg.eigvals(self.J)
        return ev[np.argsort(-np.abs(ev), kind="stable")]

    def test(self, iterates: list[np.ndarray]) -> list[tuple[float, float]]:
        """The loop's test quantities at each iterate: residual |H(x) - x| / |H(x) - ref| and the relative
        change of the gel force since the previous iterate (inf at the first)."""
        out = []
        for k, x in enumerate(iterates):
            xt = self.H(x)
            res = float(np.linalg.norm(xt - x) / max(np.linalg.norm(xt - self.ref), 1e-300))
            f = self.force(x)
            df = math.inf if k == 0 else abs(f - self.force(iterates[k - 1])) / max(abs(f), 1e-300)
            out.append((res, df))
        return out


def converged_at(history: list[tuple[float, float]], tol: float) -> int | None:
    """First iteration (1-based) whose residual and force change are both below ``tol``."""
    return next((k + 1 for k, (r, d) in enumerate(history) if r < tol and d < tol), None)


def replay(model: AffineCoupling, accelerator: Accelerator, *, tol: float, max_iterations: int = 30,
           x0: np.ndarray | None = None) -> list[np.ndarray]:
    """The iterates the coupling loop takes on the model with ``accelerator``, up to convergence at ``tol``."""
    x = (model.ref if x0 is None else x0).astype(float).copy()
    accelerator.reset()
    iterates = [x]
    while len(iterates) < max_iterations and converged_at(model.test(iterates), tol) is None:
        x = accelerator.next(x, model.H(x))
        iterates.append(x)
    return iterates


def minimal_residual_iterates(model: AffineCoupling, n: int, x0: np.ndarray | None = None) -> list[np.ndarray]:
    """x0 and the iterates x_k (k = 1..n-1) of smallest residual |H(x) - x| over x0 + K_k(J - I, r0)."""
    x0 = (model.ref if x0 is None else x0).astype(float).copy()
    A = model.J - np.eye(model.J.shape[0])
    r0 = model.H(x0) - x0
    iterates, basis, v = [x0], [], r0.copy()
    for _ in range(1, n):
        basis.append(v / max(np.linalg.norm(v), 1e-300))
        v = A @ basis[-1]
        Q, _ = np.linalg.qr(np.column_stack(basis))
        c, *_ = np.linalg.lstsq(A @ Q, -r0, rcond=None)
        iterates.append(x0 + Q @ c)
    return iterates
