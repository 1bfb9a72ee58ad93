"""The paper's study, regenerated: Tables I-III, the seed-only / DGB-only ablation, homotopy classes
and Fréchet spread, beside the paper's numbers (``study/paper/``, see ``docs/paper.md``) and the geodesic bound.

* :mod:`~ditree_gym.study.catalogue`: which studies exist, what each plans and fuses, where it lives;
* :mod:`~ditree_gym.study.planning`: planning the candidates (resumable; local process pool or Ray);
* :mod:`~ditree_gym.study.analysis`: fusing the pools and writing the tables (plans nothing);
* :mod:`~ditree_gym.study.figures`: the pool figures, gain overviews and the Fréchet figure.

The command line is ``ditree-gym study factorial|rs|ablation|homotopy|all``. The catalogue is
imported with the package; the planning and the tables on first use (``ditree-gym --help`` reads
the catalogue alone).
"""

from ditree_gym.study.catalogue import MANIFEST, PLANNED_STUDIES, STUDIES

__all__ = ["BACKENDS", "MANIFEST", "PLANNED_STUDIES", "STUDIES", "StudyError", "plan_study", "write_tables"]


def __getattr__(name: str):
    if name == "write_tables":
        from ditree_gym.study.analysis import write_tables

        return write_tables
    if name in ("BACKENDS", "StudyError", "plan_study"):
        from ditree_gym.study import planning

        return getattr(planning, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
