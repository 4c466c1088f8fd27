"""The plan of a sweep: shard keys, seeds, cascade counts and store regions (pure, no Dask).

Everything a run does is derived here from the spec alone, so a plan can be inspected and tested
without a cluster (STYLE.md: plan apart from run). A shard's random stream depends only on the
spec's seed and the shard's key ``(st_index, shard_index)`` (DESIGN.md, data flow), never on the
worker, the time or the order in which shards finish.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.model import nebula
from pipeline.model.evaluation import CombinationGrid
from pipeline.model.grid import BinGrid
from pipeline.sweep.spec import SweepSpec


@dataclass(frozen=True, order=True)
class ShardKey:
    """Identity of one Monte-Carlo shard: the St_L index and the shard index within it."""

    st_index: int
    shard_index: int

    @property
    def name(self) -> str:
        """File-name and Dask-key friendly label, e.g. ``st003-shard0012``."""
        return f"st{self.st_index:03d}-shard{self.shard_index:04d}"


def shard_seed(seed: int, key: ShardKey) -> np.random.SeedSequence:
    """Random stream of a shard: ``SeedSequence(seed, spawn_key=(st_index, shard_index))``."""
    return np.random.SeedSequence(int(seed), spawn_key=(key.st_index, key.shard_index))


def shard_cascades(cascades: int, shards: int, shard_index: int) -> int:
    """Cascades run by one shard: ``cascades`` split as evenly as possible, larger shards first."""
    if not 0 <= shard_index < shards:
        raise ValueError(f"shard_index {shard_index} outside 0..{shards - 1}")
    base, extra = divmod(int(cascades), int(shards))
    return base + (1 if shard_index < extra else 0)


def error_group(shard_index: int, groups: int) -> int:
    """The jackknife group of a shard: ``shard_index mod groups`` (docs/model.md#monte-carlo).

    Round robin keeps the groups' sizes within one shard of each other, and with
    :func:`shard_cascades` (larger shards first) within one cascade per shard of each other.
    """
    if groups < 1:
        raise ValueError(f"groups must be >= 1, got {groups}")
    if shard_index < 0:
        raise ValueError(f"shard_index must be >= 0, got {shard_index}")
    return int(shard_index) % int(groups)


@dataclass(frozen=True)
class ShardTask:
    """Everything one shard task needs: key, Stokes number, cascade count and seed."""

    key: ShardKey
    St_L: float
    cascades: int
    seed: int

    def seed_sequence(self) -> np.random.SeedSequence:
        return shard_seed(self.seed, self.key)


@dataclass(frozen=True)
class Plan:
    """The full, deterministic work list of a sweep."""

    spec: SweepSpec
    grid: BinGrid
    St_L: tuple[float, ...]
    levels: tuple[int, ...]  # the cascade levels stored, N = 1..N_max
    shard_tasks: tuple[ShardTask, ...]  # empty for the exact method

    @property
    def method(self) -> str:
        return self.spec.cascade.method

    def shards_of(self, st_index: int) -> tuple[ShardTask, ...]:
        return tuple(t for t in self.shard_tasks if t.key.st_index == st_index)

    @property
    def error_groups(self) -> int:
        """Shard groups of the Monte-Carlo error estimate; 0 when there is none (exact method,
        or ``cascade.error_groups = 1``)."""
        g = self.spec.cascade.error_groups if self.method == "montecarlo" else None
        return int(g) if g is not None and g >= 2 else 0

    def error_groups_of(self, st_index: int) -> tuple[tuple[ShardTask, ...], ...]:
        """The shards of one ``St_L`` by jackknife group (:func:`error_group`); empty without
        an error estimate."""
        G = self.error_groups
        if not G:
            return ()
        tasks = self.shards_of(st_index)
        return tuple(
            tuple(t for t in tasks if error_group(t.key.shard_index, G) == g) for g in range(G)
        )

    def dask_key(self, stage: str, *parts: object) -> str:
        """A Dask key unique to this spec, so two runs on one scheduler never collide."""
        label = "-".join(str(p) for p in parts)
        return f"cascade-{stage}-{self.spec.spec_hash[:12]}-{label}"


def make_plan(spec: SweepSpec) -> Plan:
    """Derive the plan of ``spec`` (pure)."""
    c = spec.cascade
    grid = c.grid
    tasks: list[ShardTask] = []
    if c.method == "montecarlo":
        for i, st in enumerate(c.St_L):
            for j in range(c.shards):
                n = shard_cascades(c.cascades, c.shards, j)
                if n > 0:
                    tasks.append(ShardTask(ShardKey(i, j), float(st), n, int(c.seed)))
    return Plan(
        spec=spec,
        grid=grid,
        St_L=tuple(float(s) for s in c.St_L),
        levels=tuple(range(1, c.levels + 1)),
        shard_tasks=tuple(tasks),
    )


def combination_grid(spec: SweepSpec) -> CombinationGrid:
    """The nebula combinations a sweep evaluates, with its restrictions as a mask (pure)."""
    n = spec.nebula
    names = tuple(v[0] for v in n.threshold_variants)
    factors = tuple((float(v[1]), float(v[2])) for v in n.threshold_variants)
    combos = CombinationGrid(
        region=nebula.region(n.region),
        alpha=tuple(n.alpha),
        F_rho=tuple(n.F_rho),
        A_ratio=tuple(n.A_ratio),
        F_beta=tuple(n.F_beta),
        threshold_names=names,
        threshold_factors=factors,
        rho_m=float(n.rho_m),
        drag_law=n.drag_law,
    )
    if not n.restrict:
        return combos
    # The sweep's rules never involve the threshold variant: one mask serves every variant.
    allowed = np.broadcast_to(n.allowed_mask()[..., None], combos.shape).copy()
    return replace(combos, allowed=allowed)
