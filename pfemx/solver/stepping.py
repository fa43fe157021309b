"""Step-size control: cut back on failure, grow back after easy steps (pure Python).

The policy of a demanding implicit code (Abaqus' automatic incrementation in spirit):
halve Δt on a failed step, at most ``max_cutbacks`` times in a row and never below
``dt_min``; after a step that converged in ≤ ``easy_iterations`` Newton iterations,
grow Δt by ``growth`` up to ``dt_max``. The last step is shortened to land on ``end``.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..scene.schema import TimeStepping

__all__ = ["StepControl", "StepFailure"]


class StepFailure(RuntimeError):
    """A step failed after every allowed cutback; the run stops cleanly with this message."""


@dataclass
class StepControl:
    """Holds the current time and step; ``propose()`` the next Δt, then ``accept``/``reject`` it."""

    ts: TimeStepping
    t: float = 0.0
    dt: float = 0.0
    consecutive_cutbacks: int = 0
    total_cutbacks: int = 0

    def __post_init__(self):
        self.t = self.ts.start
        self.dt = self.ts.dt

    @property
    def finished(self) -> bool:
        """True once the end time is reached (to a relative 1e-12)."""
        return self.t >= self.ts.end - 1e-12 * max(1.0, abs(self.ts.end))

    def propose(self) -> float:
        """The step to try now, shortened so that the run lands exactly on ``end``."""
        remaining = self.ts.end - self.t
        dt = min(self.dt, remaining)
        if remaining - dt < 1e-9 * self.ts.dt:  # avoid a sliver step at the end
            dt = remaining
        return dt

    def accept(self, dt: float, newton_iterations: int) -> None:
        """Advance by ``dt``; grow the step after an easy one."""
        self.t = self.ts.end if abs(self.ts.end - (self.t + dt)) < 1e-12 * max(1, abs(self.ts.end)) else self.t + dt
        self.consecutive_cutbacks = 0
        if newton_iterations <= self.ts.easy_iterations:
            self.dt = min(self.ts.dt_max, self.dt * self.ts.growth)

    def reject(self, dt: float, why: str) -> None:
        """Halve the step; raise :class:`StepFailure` when no cutback is left."""
        self.consecutive_cutbacks += 1
        self.total_cutbacks += 1
        new = 0.5 * dt
        if self.consecutive_cutbacks > self.ts.max_cutbacks:
            limit = f"{self.ts.max_cutbacks} consecutive cutbacks used (time.max_cutbacks)"
        elif new < self.ts.dt_min * (1 - 1e-12):
            limit = f"halving dt = {dt:.3g} s would go below time.dt_min = {self.ts.dt_min:.3g} s"
        else:
            self.dt = new
            return
        raise StepFailure(f"step from t = {self.t:.6g} s with dt = {dt:.3g} s failed ({why}); "
                          f"no cutback left: {limit}")
