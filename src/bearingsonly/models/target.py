"""Target motion models: constant velocity (1) and static (F = I).

Both are linear-Gaussian, ``x_k = F x_{k-1} + v_{k-1}``, ``v ~ N(0, Q)``, over the
target's *absolute* state (the observer enters only the measurement: docs/design.rst,
"Conventions and units").
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["ConstantVelocity", "MotionModel", "StaticTarget"]


class MotionModel(Protocol):
    """What filters, bounds and the quantizer need from a target model."""

    @property
    def ndim(self) -> int: ...
    @property
    def F(self) -> NDArray[np.float64]: ...
    @property
    def Q(self) -> NDArray[np.float64]: ...
    def propagate(
        self, x: NDArray[np.float64], *, rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class ConstantVelocity:
    r"""Nearly-constant-velocity model (1), state ``[x, y, vx, vy]`` (km, km/s).

    .. math::
        F = \begin{bmatrix} I & \Delta t I \\ 0 & I \end{bmatrix},\quad
        Q = q \begin{bmatrix} \Delta t^3/3\, I & \Delta t^2/2\, I \\
                              \Delta t^2/2\, I & \Delta t\, I \end{bmatrix}

    Parameters
    ----------
    dt : float
        Step Δt (s).
    q : float
        Process-noise intensity (km²/s³); docs/design.rst, "The value of q",
        explains why the built-in scenarios use ``1e-11`` rather than the paper's printed ``1e-5``.
    """

    dt: float
    q: float

    @property
    def ndim(self) -> int:
        return 4

    # F and Q are cached (read-only): the planners ask for them on every plan, and
    # building them anew was a tenth of a greedy decision.
    @cached_property
    def F(self) -> NDArray[np.float64]:
        F = np.eye(4)
        F[0, 2] = F[1, 3] = self.dt
        F.setflags(write=False)
        return F

    @cached_property
    def Q(self) -> NDArray[np.float64]:
        dt, I2 = self.dt, np.eye(2)
        Q = self.q * np.block([[dt**3 / 3 * I2, dt**2 / 2 * I2], [dt**2 / 2 * I2, dt * I2]])
        Q.setflags(write=False)
        return Q

    @cached_property
    def noise_factor(self) -> NDArray[np.float64]:
        """Lower Cholesky factor of Q (zeros when q = 0)."""
        return np.linalg.cholesky(self.Q) if self.q > 0 else np.zeros((4, 4))

    def propagate(
        self, x: NDArray[np.float64], *, rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """One step of (1) for states ``x (..., 4)``; noise-free when ``rng`` is None.

        The noise is ``L w`` with ``L Lᵀ = Q`` and ``w`` standard normal (one draw
        of shape ``(..., 4)``), not ``rng.multivariate_normal``, which factorises
        Q again on every call.
        """
        out = x @ self.F.T
        if rng is not None and self.q > 0:
            out += rng.standard_normal(out.shape) @ self.noise_factor.T
        return out


@dataclass(frozen=True)
class StaticTarget:
    """Static target, ``F = I`` and no process noise (paper §7.1).

    Decision: the state is the 2-D position ``[x, y]`` (km). A 4-state model with
    zero velocity would carry a singular covariance (zero velocity variance) into
    every Cholesky factorisation; the 2-state form is the clean one (docs/design.rst,
    "The value of q").
    Results are padded to 4 states with zero velocity by the simulation.
    """

    @property
    def ndim(self) -> int:
        return 2

    @property
    def F(self) -> NDArray[np.float64]:
        return np.eye(2)

    @property
    def Q(self) -> NDArray[np.float64]:
        return np.zeros((2, 2))

    def propagate(
        self, x: NDArray[np.float64], *, rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """The identity: a static target does not move (``rng`` is unused)."""
        return np.array(x, dtype=float, copy=True)
