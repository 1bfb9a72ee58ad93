"""What a planner asks an action proposer: :class:`ProposalQuery`, one row per edge being grown.

It lives on the sampler's floor, below the planners that send it (:mod:`ditree_gym.planners.proposer`
holds the protocol, :class:`~ditree_gym.planners.proposer.ActionProposer`) and beside the learned
sampler and its closed-loop evaluation that answer it. numpy only: importing it loads no torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ProposalQuery:
    """One row per edge being grown. Maze units, world frame, unless stated otherwise.

    ``qpos``: (B, H, 15) the last H states' qpos, oldest first (the earliest state repeated when
    fewer than H exist, i.e. near the root); ``qvel``: (B, H, 14); ``prev_action``: (B, 8) the
    action that led to the newest state (zeros at the root); ``target_xy``: (B, 2) the steering
    target; ``local_map``: (B, 20, 20) float32 occupancy around the newest state in its heading
    frame (``MazeMap.local_map(xy, yaw)``); ``action_dim``: A, the robot's actions per step (what a
    proposer returns: (B, chunk, A)). The robot builds it (``Robot.query``); another robot fills
    ``qpos`` / ``qvel`` with its own state's position and velocity parts. ``action_low`` /
    ``action_high``: (A,) the robot's action bounds (what a proposer's actions should span; the
    planners set them, :meth:`~ditree_gym.robots.base.Robot.proposal_query`); None: [-1, 1], the Ant's.
    """

    qpos: np.ndarray
    qvel: np.ndarray
    prev_action: np.ndarray
    target_xy: np.ndarray
    local_map: np.ndarray
    action_dim: int = 8
    action_low: np.ndarray | None = None
    action_high: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.qpos)
