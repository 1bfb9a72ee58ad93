"""The study's catalogue: which studies exist, what each plans, which pools it fuses and where they live.

One table, read by the planning (:mod:`~ditree_gym.study.planning`), the tables
(:mod:`~ditree_gym.study.analysis`) and the command line (``ditree-gym study``) alike. A study
root (``results/study`` by default) holds one folder per *planned* study (``<root>/<study>/``:
its :data:`MANIFEST` and one sub-folder of candidates per scenario); the studies that plan
nothing of their own (the ablation, homotopy) read those folders. Plain data, importing nothing:
``ditree-gym --help`` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The study root ``ditree-gym study`` plans into and reads (``--out``), as committed in ``results/``.
DEFAULT_ROOT = "results/study"
#: Each robot's default study root (``ditree-gym study --robot``), both committed: the Ant's is the
#: paper's study, the car's its Table I at 60 CPU-s per candidate. A study folder holds one robot's
#: runs (its manifests name it), so the two never mix.
STUDY_ROOTS: dict[str, str] = {"ant": DEFAULT_ROOT, "car": "results/study-car"}
#: What a planned study's folder is (``<root>/<study>/study.json``: its candidates, budget, sampler).
MANIFEST = "study.json"


@dataclass(frozen=True)
class Pool:
    """A pool the study fuses on each scenario: the candidates of ``preset`` (``planners/<preset>.toml``),
    saved in the planned study ``study``'s folder; the fused result is saved beside them as
    ``fused``; a row counts as a pool with ``min_successes`` successful candidates. Its table is
    ``<table>.csv/.md/.json``, with the paper's ``paper`` table beside it; with ``headline`` (the
    prefix of the paper's averages in ``headline.csv``), the markdown shows the paper's numbers and
    averages and each pool is drawn (Tables I and II; the ablation's subsets are neither)."""

    name: str
    study: str
    preset: str
    fused: str
    min_successes: int
    table: str
    paper: str
    headline: str | None = None


@dataclass(frozen=True)
class Study:
    """A study of ``ditree-gym study <name>``: its ``about`` (``--help``), the planned studies it
    plans first (``plans``), and the pools its tables are made of. A planned study has a
    ``preset``, the agent whose candidates it plans into ``<root>/<name>/``."""

    name: str
    about: str
    plans: tuple[str, ...]
    pools: tuple[Pool, ...]
    preset: str | None = None

    @property
    def reads(self) -> tuple[str, ...]:
        """The planned studies whose folders its tables read."""
        return tuple(dict.fromkeys(p.study for p in self.pools))


# Table I and the ablation need two successful candidates (a single one leaves nothing to fuse);
# Table II keeps a single survivor as a 0.0 % row, as the paper does.
_FACTORIAL = Pool("factorial", "factorial", "factorial", "hgraph", 2, "table1_factorial", "table1_factorial",
                  "factorial")
_SEED_ONLY = Pool("seed-only", "factorial", "seed-only", "hgraph-seed-only", 2, "ablation_seed-only",
                  "table1_factorial")
_DGB_ONLY = Pool("dgb-only", "factorial", "dgb-only", "hgraph-dgb-only", 2, "ablation_dgb-only", "table1_factorial")
_RS = Pool("rs", "rs", "rs-sweep", "hgraph", 1, "table2_rs", "table2_rs", "rs")

#: Every study, in the order ``study all`` writes their tables: Table I's factorial pool (15 seed x
#: DGB candidates), its seed-only and DGB-only subsets (the *same* files, no replanning), Table
#: II's RS sweep (and Table III, its straightness), and the homotopy analysis of both pools.
STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("factorial", "Table I (15 seed x DGB candidates per scenario, fused)", ("factorial",), (_FACTORIAL,),
          preset="factorial"),
    Study("ablation", "its seed-only and DGB-only subsets", ("factorial",), (_SEED_ONLY, _DGB_ONLY)),
    Study("rs", "Table III (the RS sweep)", ("rs",), (_RS,), preset="rs-sweep"),
    Study("homotopy", "h-signature classes and Frechet spread (plans nothing)", (), (_FACTORIAL, _RS)),
)}
#: ``ditree-gym study all``: every study of :data:`STUDIES`.
ALL = "all"
#: ``ditree-gym study verify``: a study folder's candidates planned again and pools fused again, compared
#: (:mod:`~ditree_gym.study.verify`).
VERIFY = "verify"
#: What ``study verify`` draws unless told: candidates planned again (a few minutes here) and pools fused again.
VERIFY_SAMPLE, VERIFY_POOLS = 4, 1
#: Where ``study verify`` writes its replans, fused pools and report unless told (a rerun reuses them).
VERIFY_OUT = "runs/verify"
#: ... for each robot's study (the Ant's is ``VERIFY_OUT``).
VERIFY_OUTS: dict[str, str] = {"ant": VERIFY_OUT, "car": "runs/verify-car"}

#: The studies that plan, each from the agent preset that defines its candidates (planners/*.toml).
PLANNED_STUDIES: dict[str, str] = {s.name: s.preset for s in STUDIES.values() if s.preset is not None}
#: Every pool the study fuses, by name (a pool of a planned study bears its name: its whole pool).
POOLS: dict[str, Pool] = {p.name: p for s in STUDIES.values() for p in s.pools}


def expand(study: str) -> list[Study]:
    """The studies ``ditree-gym study <study>`` runs (:data:`ALL`: every one, in table order)."""
    if study == ALL:
        return list(STUDIES.values())
    if study not in STUDIES:
        raise ValueError(f"unknown study {study!r}; known: {', '.join([*STUDIES, ALL])}")
    return [STUDIES[study]]
