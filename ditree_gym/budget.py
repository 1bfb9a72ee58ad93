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
    edges attempted, sampler queries); the first spent ends the run.

    ``polls`` replaces the clock by a recorded cut: the run's time is spent at its ``polls``-th
    question "is my time spent?" (:attr:`Meter.time_polls`), wherever the machine's clock would
    have stood. A run recorded with its polls is planned again to exactly the point where its
    clock stopped it, on any machine (:func:`reproduction_budget`); it cannot be given with
    ``seconds``."""

    seconds: float | None = None
    iterations: int | None = None
    clock: str = DEFAULT_CLOCK
    polls: int | None = None

    def __post_init__(self):
        if self.clock not in CLOCKS:
            raise ValueError(f"budget clock must be one of {CLOCKS}, got {self.clock!r}")
        if self.seconds is None and self.iterations is None and self.polls is None:
            raise ValueError("no planning budget: give seconds (e.g. budget=120) and/or iterations")
        if self.seconds is not None:
            s = check_number("the time budget", self.seconds, "a positive number of seconds")
            if not (math.isfinite(s) and s > 0):
                raise ValueError(f"the time budget must be a positive number of seconds, got {self.seconds!r}")
            object.__setattr__(self, "seconds", s)
        if self.iterations is not None:
            object.__setattr__(self, "iterations", check_positive_int("the iteration budget", self.iterations))
        if self.polls is not None:
            if self.seconds is not None:
                raise ValueError("a budget of polls replaces the clock (a recorded cut, replayed): give it "
                                 "without seconds")
            object.__setattr__(self, "polls", check_positive_int("the budget's clock polls", self.polls))

    @classmethod
    def of(cls, budget: "Budget | float | dict | None" = None, iterations: int | None = None) -> "Budget":
        """A Budget from a Budget, a number of seconds, :meth:`as_dict`'s dict or None, with
        ``iterations`` added or replaced."""
        if isinstance(budget, dict):
            budget = cls(**budget)
        if isinstance(budget, Budget):
            return budget if iterations is None else cls(budget.seconds, iterations, budget.clock, budget.polls)
        return cls(seconds=budget, iterations=iterations)

    def as_dict(self) -> dict:
        # polls only when set: the manifests and identities of every run made without them stay as they were.
        return {"seconds": self.seconds, "iterations": self.iterations, "clock": self.clock,
                **({"polls": self.polls} if self.polls is not None else {})}

    def record(self) -> dict:
        """The entries a run's ``params`` records for its budget (part of its identity)."""
        return {"budget_seconds": self.seconds, "budget_iterations": self.iterations, "budget_clock": self.clock,
                **({"budget_polls": self.polls} if self.polls is not None else {})}

    def start(self) -> "Meter":
        """A :class:`Meter` running from now."""
        return Meter(self)


def reproduction_budget(params: dict, status: str, time_polls: int) -> Budget:
    """The budget that plans a recorded run again to exactly where it ended, on any machine.

    ``params``: the run's recorded params (its ``budget_*`` entries); ``status``: how it ended;
    ``time_polls``: its :attr:`Meter.time_polls`. The clock is replaced by the recorded cut: a run
    its clock stopped (``"time"``) stops at the same poll, any other run gets one poll more than it
    made, which it never reaches, since it ends as it ended (at the goal, or out of iterations). The
    iteration budget is kept. A CPU-second budget cuts a run at a point that depends on the machine
    (a candidate that took 118 of 120 CPU-s here may time out on a slower one); this budget does not.
    """
    polls = check_positive_int("a run's recorded time polls", time_polls + (status != "time"))
    return Budget(iterations=params.get("budget_iterations"), clock=params.get("budget_clock", DEFAULT_CLOCK),
                  polls=polls)


class Meter:
    """A started budget: :meth:`spent` says whether the run must stop and why; it also keeps the
    run's elapsed and CPU seconds since the start (what results report, whatever the clock)."""

    def __init__(self, budget: Budget):
        self.budget = budget
        self._clock = CLOCK_FUNCS[budget.clock]
        self.t_start, self.cpu_start = time.perf_counter(), time.process_time()
        self._deadline = self._clock() + budget.seconds if budget.seconds is not None else math.inf
        self._max_iter = budget.iterations if budget.iterations is not None else math.inf
        #: How many times the run asked whether its time is spent. A run cut by its clock stopped at
        #: its last poll, so this count, recorded with the result, says exactly where a machine's
        #: clock cut it: a reproduction on another machine stops at the same poll (docs/reproduction.md).
        self.time_polls = 0

    def out_of_time(self) -> bool:
        self.time_polls += 1
        if self.budget.polls is not None:  # a recorded cut, replayed (Budget.polls): no clock is read
            return self.time_polls >= self.budget.polls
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
