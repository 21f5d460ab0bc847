"""Joint trajectories sampled at a fixed controller period."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Trajectory"]


@dataclass(frozen=True)
class Trajectory:
    """Joint positions/velocities/accelerations sampled every ``period_s``.

    Sample ``i`` is at time ``i * period_s``; the last sample is the goal, at rest.

    Attributes:
        period_s: sampling period [s] (the controller period, e.g. 0.008 or 0.030).
        q: (T, 6) joint positions [rad].
        qd: (T, 6) joint velocities [rad/s].
        qdd: (T, 6) joint accelerations [rad/s^2].
    """

    period_s: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]

    def __post_init__(self) -> None:
        if not self.period_s > 0:
            raise ValueError(f"Trajectory.period_s must be > 0, got {self.period_s}")
        if self.q.ndim != 2 or len(self.q) == 0:
            raise ValueError(f"Trajectory.q must be (T, dof) with T >= 1, got {self.q.shape}")
        if self.qd.shape != self.q.shape or self.qdd.shape != self.q.shape:
            raise ValueError(f"Trajectory q/qd/qdd shapes differ: {self.q.shape}, {self.qd.shape}, {self.qdd.shape}")

    def __len__(self) -> int:
        return len(self.q)

    @property
    def duration_s(self) -> float:
        return (len(self.q) - 1) * self.period_s

    @property
    def t_s(self) -> NDArray[np.float64]:
        """(T,) sample times [s]."""
        return np.arange(len(self.q)) * self.period_s

    @property
    def q_start(self) -> NDArray[np.float64]:
        return self.q[0]

    @property
    def q_goal(self) -> NDArray[np.float64]:
        return self.q[-1]

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        """Join trajectories end to start (each next one starts where the previous ended)."""
        if not parts:
            raise ValueError("Trajectory.concatenate needs at least one trajectory")
        period = parts[0].period_s
        if any(abs(p.period_s - period) > 1e-12 for p in parts):
            raise ValueError("Trajectory.concatenate: all parts must share one period")
        for a, b in zip(parts[:-1], parts[1:]):
            if np.max(np.abs(a.q[-1] - b.q[0])) > 1e-6:
                raise ValueError("Trajectory.concatenate: parts do not join (q jump > 1e-6 rad)")
        q = [parts[0].q] + [p.q[1:] for p in parts[1:]]
        qd = [parts[0].qd] + [p.qd[1:] for p in parts[1:]]
        qdd = [parts[0].qdd] + [p.qdd[1:] for p in parts[1:]]
        return Trajectory(period, np.concatenate(q), np.concatenate(qd), np.concatenate(qdd))
