"""The learned policy alone as an agent: ``policy-mpc``, the learning-only baseline (no tree).

::

    agent = make_agent("policy-mpc")                    # planners/policy-mpc.toml: flow sampler, seed 42
    result = agent.plan("Narrow", budget=60, out="runs/mpc")
    result.success, result.stats["attempts"], result.stats["collisions"]

The planner, and why it is the baseline DiTree's paper argues against, is
:class:`~ditree_gym.planners.mpc.PolicyMPC`.
"""

from __future__ import annotations

from ditree_gym.agents.base import Agent, RunConfig, RunSpec, register_planner
from ditree_gym.checks import check_positive_int
from ditree_gym.planners.mpc import PolicyMPC
from ditree_gym.planners.params import MPC_TIMEOUT_STEPS


class PolicyMPCAgent(Agent):
    """The sampler alone, executed from the start in closed loop toward the goal and restarted from the
    start on a collision, a flip or a timeout, until the budget is spent (one run; no tree). What it
    shows, beside the ``baseline`` agent on the same problem with the same sampler, is what DiTree's
    tree adds.

    Arguments: ``seed`` (the run's seed), ``rs`` (the sampler's refinement strength, in [0, 1]; 1:
    generated from noise, as the baseline), ``timeout_steps`` (env steps after which an attempt that
    has neither reached the goal nor collided is restarted; default
    :data:`~ditree_gym.planners.params.MPC_TIMEOUT_STEPS`), ``proposer`` (``"flow"``, the learned
    sampler, by default; ``"flow-torch"``; ``"uniform"`` gives random torques in closed loop, a floor;
    or a factory ``rs -> ActionProposer``), ``budget`` (seconds) and/or ``iterations`` (*sampler
    queries*, each followed by the proposer's ``action_horizon`` env steps: 2 for the flow sampler),
    ``progress``. There is no DGB (every query steers to the goal: DGB 1), no edge length, batch,
    planner revision or physics threads; ``revision`` and ``physics_threads`` are refused unless
    left at 1.

    :meth:`plan` returns a :class:`~ditree_gym.planners.results.PlanResult` (label
    ``seed<seed>-dgb1-rs<rs>``): the replayed trajectory of the attempt that reached the goal (a
    failure: the valid prefix that came nearest it), ``iterations`` (sampler queries), ``tree_size``
    (1 + attempts; the figure draws every attempt from the start), and ``stats`` with ``attempts``,
    ``collisions``, ``flips``, ``timeouts``, ``env_steps``, ``cpu_time_to_solution`` and more
    (:class:`~ditree_gym.planners.mpc.PolicyMPC`). Its ``params`` record ``planner = "policy-mpc"``
    and ``timeout_steps``, which its ``proposer_identity`` carries too: a saved policy-MPC result is
    never taken for a DiTree run of the same seed, DGB 1 and RS, nor the other way round (same label,
    another run: the folder refuses it). Saving, resuming, ``predict`` and ``evaluate_policy`` work
    as for every single-run agent.
    """

    name = "policy-mpc"

    def __init__(self, seed: int = 42, rs: float = 1.0, *, timeout_steps: int = MPC_TIMEOUT_STEPS, revision: int = 1,
                 physics_threads: int = 1, **kwargs):
        for label, value in (("revision", revision), ("physics_threads", physics_threads)):
            if value != 1 or isinstance(value, bool):
                raise ValueError(f"agent {self.name!r} runs one closed-loop rollout at a time, with no tree: it has no "
                                 f"planner revision or physics threads ({label} must be 1 or left out, got {value!r})")
        self.seed, self.rs = seed, rs
        self.timeout_steps = check_positive_int("timeout_steps", timeout_steps)
        # ``edge_steps`` is the longest stretch executed from one start: what ``params["edge_steps"]`` records.
        super().__init__(edge_steps=self.timeout_steps, batch=1, **kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, 1.0, self.rs)]

    def reference(self) -> str | None:
        return self.candidates()[0].label

    def config(self) -> dict:
        return dict(super().config(), planner="policy-mpc", timeout_steps=self.timeout_steps)

    planner_kind = "policy-mpc"

    def settings(self) -> dict:
        return {"timeout_steps": self.timeout_steps}


def build_mpc(config: RunConfig) -> PolicyMPC:
    """The :class:`PolicyMPC` of ``config`` (registered as planner kind ``"policy-mpc"``)."""
    run = config.run
    if run.dgb != 1.0:
        raise ValueError(f"agent {config.agent!r} steers every query to the goal (DGB 1), got a run with DGB {run.dgb!r}")
    return PolicyMPC(config.robot_of(), config.make_proposer(), seed=run.seed,
                     timeout_steps=config.setting("timeout_steps", MPC_TIMEOUT_STEPS),
                     record={"agent": config.agent, "rs": run.rs, "proposer": config.proposer})


register_planner("policy-mpc", build_mpc)


#: The agents of this module, by registry name (:data:`ditree_gym.agents.registry.AGENTS` takes them in).
MPC_AGENTS: dict[str, type[Agent]] = {PolicyMPCAgent.name: PolicyMPCAgent}
