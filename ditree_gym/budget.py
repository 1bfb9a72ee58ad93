"""The planning budget and the meter every planner polls: when a run must stop.

As OMPL hands a termination condition to ``solve``, a planner receives a :class:`Budget` (seconds
on a clock and/or iterations) and polls the :class:`Meter` it starts; neither knows what is planned.
The budget owns its record keys (:meth:`Budget.record`), the entries of a run's ``params`` that
say how much it was given, and :func:`resolve_budget` is the one place a command line's flags, an
agent's preset and a clock become a budget (``plan`` and ``study`` alike).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from ditree_gym.checks import check_number, check_positive_int

#: Clocks a time budget can be measured on: ``"wall"`` (elapsed time, what a user waits) or
#: ``"cpu"`` (the planning process's CPU time: the same on a busy machine as on an idle one, so a
#: study run beside other work gives each candidate the compute it would get alone).
CLOCKS = ("wall", "cpu")
CLOCK_FUNCS = {"wall": time.perf_counter, "cpu": time.process_time}
#: What every command line defaults to (study, plan, benchmarks).
DEFAULT_CLOCK = "cpu"


@dataclass(frozen=True)
class Budget:
    """A planning budget: ``seconds`` on ``clock`` and/or ``iterations`` (what the planner counts:
    edges attempted, sampler queries); the first spent ends the run."""

    seconds: float | None = None
    iterations: int | None = None
    clock: str = DEFAULT_CLOCK

    def __post_init__(self):
        if self.clock not in CLOCKS:
            raise ValueError(f"budget clock must be one of {CLOCKS}, got {self.clock!r}")
        if self.seconds is None and self.iterations is None:
            raise ValueError("no planning budget: give seconds (e.g. budget=120) and/or iterations")
        if self.seconds is not None:
            s = check_number("the time budget", self.seconds, "a positive number of seconds")
            if not (math.isfinite(s) and s > 0):
                raise ValueError(f"the time budget must be a positive number of seconds, got {self.seconds!r}")
            object.__setattr__(self, "seconds", s)
        if self.iterations is not None:
            object.__setattr__(self, "iterations", check_positive_int("the iteration budget", self.iterations))

    @classmethod
    def of(cls, budget: "Budget | float | dict | None" = None, iterations: int | None = None) -> "Budget":
        """A Budget from a Budget, a number of seconds, :meth:`as_dict`'s dict or None, with
        ``iterations`` added or replaced."""
        if isinstance(budget, dict):
            budget = cls(**budget)
        if isinstance(budget, Budget):
            return budget if iterations is None else cls(budget.seconds, iterations, budget.clock)
        return cls(seconds=budget, iterations=iterations)

    def as_dict(self) -> dict:
        return {"seconds": self.seconds, "iterations": self.iterations, "clock": self.clock}

    def record(self) -> dict:
        """The entries a run's ``params`` records for its budget (part of its identity)."""
        return {"budget_seconds": self.seconds, "budget_iterations": self.iterations, "budget_clock": self.clock}

    def start(self) -> "Meter":
        """A :class:`Meter` running from now."""
        return Meter(self)


class Meter:
    """A started budget: :meth:`spent` says whether the run must stop and why; it also keeps the
    run's elapsed and CPU seconds since the start (what results report, whatever the clock)."""

    def __init__(self, budget: Budget):
        self.budget = budget
        self._clock = CLOCK_FUNCS[budget.clock]
        self.t_start, self.cpu_start = time.perf_counter(), time.process_time()
        self._deadline = self._clock() + budget.seconds if budget.seconds is not None else math.inf
        self._max_iter = budget.iterations if budget.iterations is not None else math.inf

    def out_of_time(self) -> bool:
        return self._clock() >= self._deadline

    def out_of_iterations(self, done: int) -> bool:
        """Whether ``done`` iterations exhaust the budget (the next one may not start)."""
        return done >= self._max_iter

    def spent(self, done: int) -> str | None:
        """``"time"``, ``"iterations"`` (``done`` of them made) or None: the run goes on."""
        if self.out_of_time():
            return "time"
        if self.out_of_iterations(done):
            return "iterations"
        return None

    def elapsed(self) -> float:
        """Wall-clock seconds since the start."""
        return time.perf_counter() - self.t_start

    def cpu(self) -> float:
        """This process's CPU seconds since the start."""
        return time.process_time() - self.cpu_start


def resolve_budget(seconds: float | None, iterations: int | None, clock: str = DEFAULT_CLOCK, *,
                   preset: Budget | None = None, who: str = "the run") -> Budget:
    """The budget of a command: the given ``seconds`` and/or ``iterations``, else the ``preset``'s
    amounts, counted on ``clock``; a ValueError naming the command-line flag at fault (``--budget``,
    ``--iterations`` or ``--clock``; the keywords of :func:`~ditree_gym.study.planning.plan_study`
    bear the same names)."""
    if seconds is None and iterations is None:
        if preset is None:
            raise ValueError(f"{who} has no preset budget: give --budget and/or --iterations")
        seconds, iterations = preset.seconds, preset.iterations
    try:
        return Budget(seconds, iterations, clock)
    except ValueError as err:
        flag = ("--clock" if "budget clock" in str(err) else
                "--budget" if "time budget" in str(err) else "--iterations")
        raise ValueError(f"{flag}: {err}") from None
