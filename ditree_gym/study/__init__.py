"""The paper's study, regenerated: Tables I-III, the seed-only / DGB-only ablation, homotopy classes
and Fréchet spread, beside the paper's numbers (``study/paper/``, see ``docs/paper.md``) and the geodesic bound.

* :mod:`~ditree_gym.study.runner`: planning the candidates (resumable; local process pool or Ray);
* :mod:`~ditree_gym.study.analysis`: fusing the pools and writing the tables (plans nothing);
* :mod:`~ditree_gym.study.figures`: the pool figures, gain overviews and the Fréchet figure.

The command line is ``ditree-gym study factorial|rs|ablation|homotopy|all``.
"""

from ditree_gym.study.analysis import write_tables
from ditree_gym.study.runner import BACKENDS, PLANNED_STUDIES, StudyError, plan_study

__all__ = ["BACKENDS", "PLANNED_STUDIES", "StudyError", "plan_study", "write_tables"]
