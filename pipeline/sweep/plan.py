"""The plan of a sweep: every task, its key, dependencies and store region (pure, no Dask).

Everything a run does is derived here from the spec alone, so a plan can be inspected and tested
without a cluster (docs/README.md#layers: plan apart from run). The plan holds every task of both
stages (docs/README.md#data-flow) as a frozen record: Monte-Carlo shards, the reduce (or exact
solve) of each ``St_L`` into its cube region, and the evaluation of each ``St_L`` into its ``imf``
region. A shard's random stream depends only on the spec's seed and the shard's key
``(st_index, shard_index)``, never on the worker, the time or the order in which shards finish.

The runner only drops what is already finished (:meth:`Plan.pending`), submits the rest and
follows progress.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from pipeline.model.combinations import CombinationGrid
from pipeline.model.grid import BinGrid
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from pipeline.store.vocabulary import CASCADE_GROUP as CUBE_GROUP
from pipeline.store.vocabulary import IMF_GROUP
from pipeline.sweep.spec import SweepSpec

STAGES = ("shard", "cascade", "evaluate")
"""Progress stages: Monte-Carlo shards, the cube of each ``St_L``, its evaluation."""


@dataclass(frozen=True, order=True)
class ShardKey:
    """Identity of one Monte-Carlo shard: the St_L index and the shard index within it."""

    st_index: int
    shard_index: int

    @property
    def name(self) -> str:
        """File-name and Dask-key friendly label, e.g. ``st003-shard0012``."""
        return f"st{self.st_index:03d}-shard{self.shard_index:04d}"


@dataclass(frozen=True)
class StoreRegion:
    """The part of the store a task writes: one ``St_L`` slab of a group (whole chunks).

    Named by the ``St_L`` label, not a position: the store keeps ``St_L`` ascending whatever
    order the spec lists it in (the spec's position ``st_index`` only names tasks and seeds).
    """

    group: str
    St_L: float


def shard_seed(seed: int, key: ShardKey) -> np.random.SeedSequence:
    """Random stream of a shard: ``SeedSequence(seed, spawn_key=(st_index, shard_index))``."""
    return np.random.SeedSequence(int(seed), spawn_key=(key.st_index, key.shard_index))


def shard_cascades(cascades: int, shards: int, shard_index: int) -> int:
    """Cascades run by one shard: ``cascades`` split as evenly as possible, larger shards first."""
    if not 0 <= shard_index < shards:
        raise ValueError(f"shard_index {shard_index} outside 0..{shards - 1}")
    base, extra = divmod(int(cascades), int(shards))
    return base + (1 if shard_index < extra else 0)


def _st_label(st_index: int) -> str:
    return f"st{st_index:03d}"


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
    """One Monte-Carlo shard: writes its shard file (no store region)."""

    stage: ClassVar[str] = "shard"
    key: ShardKey
    St_L: float
    cascades: int
    seed: int
    levels: int
    prune_level: int
    grid: BinGrid
    params: ModelParameters = DEFAULT_PARAMETERS  # Gamma, multiplier widths (the sampler's)

    @property
    def st_index(self) -> int:
        return self.key.st_index

    @property
    def name(self) -> str:
        return f"shard-{self.key.name}"

    @property
    def deps(self) -> tuple[str, ...]:
        return ()

    @property
    def region(self) -> StoreRegion | None:
        return None

    def seed_sequence(self) -> np.random.SeedSequence:
        return shard_seed(self.seed, self.key)


class _CubeRegionTask:
    """What the tasks that write one ``St_L``'s cube region share: their stage and region."""

    stage: ClassVar[str] = "cascade"
    St_L: float  # (a field of every subclass)

    @property
    def region(self) -> StoreRegion | None:
        return StoreRegion(CUBE_GROUP, self.St_L)


@dataclass(frozen=True)
class ReduceTask(_CubeRegionTask):
    """Sum one ``St_L``'s shard files into its cube region (after all its shards)."""

    st_index: int
    St_L: float
    shards: tuple[ShardKey, ...]
    # how to recompute each shard (same order): a file found damaged when it is read is moved
    # aside and recomputed by this task, never summed (pipeline.store.shards.read_or_recompute)
    recipes: tuple[ShardTask, ...] = ()

    @property
    def name(self) -> str:
        return f"reduce-{_st_label(self.st_index)}"

    @property
    def deps(self) -> tuple[str, ...]:
        return tuple(f"shard-{k.name}" for k in self.shards)


@dataclass(frozen=True)
class ExactTask(_CubeRegionTask):
    """Stream the exact solver's levels of one ``St_L`` into its cube region.

    With ``combinations``, also evaluate them on each level as it is stored (the values the
    cube holds, so the same result as evaluating the cube) and hand the evaluation to this
    ``St_L``'s evaluate task, which then need not read the cube back.
    """

    st_index: int
    St_L: float
    levels: int
    grid: BinGrid
    params: ModelParameters = DEFAULT_PARAMETERS  # Gamma, multiplier widths (the kernels')
    combinations: CombinationGrid | None = None

    @property
    def name(self) -> str:
        return f"exact-{_st_label(self.st_index)}"

    @property
    def deps(self) -> tuple[str, ...]:
        return ()


@dataclass(frozen=True)
class CopyCubeTask(_CubeRegionTask):
    """Copy one ``St_L``'s exact cube region from another run's store whose spec has the same
    :attr:`~pipeline.sweep.spec.SweepSpec.cube_identity` (so the same cube), checking every
    plane as a fresh write would; ``fallback`` is the solve it replaces, run instead if the
    source turns out unreadable or damaged."""

    st_index: int
    St_L: float
    source: str  # the other run's store
    fallback: ExactTask

    @property
    def name(self) -> str:
        return f"copy-{_st_label(self.st_index)}"

    @property
    def deps(self) -> tuple[str, ...]:
        return ()


@dataclass(frozen=True)
class EvaluateTask:
    """Evaluate every nebula combination of one ``St_L`` into its ``imf`` region."""

    stage: ClassVar[str] = "evaluate"
    st_index: int
    St_L: float
    grid: BinGrid
    combinations: CombinationGrid
    cascade: str  # name of the task that writes this St_L's cube region
    params: ModelParameters = DEFAULT_PARAMETERS  # We*, Phi_1 factor, mass-loading limit, rho_s
    # Monte-Carlo error estimate: this St_L's shards by jackknife group (:func:`error_group`);
    # empty when there is none. Their files must still be on disk when the task runs.
    error_groups: tuple[tuple[ShardKey, ...], ...] = ()
    # how to recompute a shard of ``error_groups`` whose file is found damaged (as ReduceTask)
    recipes: tuple[ShardTask, ...] = ()

    @property
    def name(self) -> str:
        return f"evaluate-{_st_label(self.st_index)}"

    @property
    def deps(self) -> tuple[str, ...]:
        # the error estimate reads the shard files themselves, not only the reduced cube
        return (self.cascade, *(f"shard-{k.name}" for g in self.error_groups for k in g))

    @property
    def region(self) -> StoreRegion | None:
        return StoreRegion(IMF_GROUP, self.St_L)


Task = ShardTask | ReduceTask | ExactTask | CopyCubeTask | EvaluateTask


def task_label(task: Task) -> str:
    """How a message names ``task``: its stage and its key in the spec's terms (the ``St_L``
    value, not its position), e.g. ``shard (St_L=0.04, shard 3)``, ``evaluate (St_L=0.01)``."""
    if isinstance(task, ShardTask):
        return f"shard (St_L={task.St_L:g}, shard {task.key.shard_index})"
    kind = task.name.split("-", 1)[0]  # reduce, exact, copy, evaluate
    return f"{kind} (St_L={task.St_L:g})"


@dataclass(frozen=True)
class Plan:
    """The full, deterministic work list of a sweep, in dependency order."""

    spec: SweepSpec
    grid: BinGrid
    St_L: tuple[float, ...]
    levels: tuple[int, ...]  # the cascade levels stored, N = 1..N_max
    combinations: CombinationGrid
    tasks: tuple[Task, ...]

    @property
    def method(self) -> str:
        return self.spec.cascade.method

    @property
    def shard_tasks(self) -> tuple[ShardTask, ...]:
        """The Monte-Carlo shards (empty for the exact method)."""
        return tuple(t for t in self.tasks if isinstance(t, ShardTask))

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

    def dask_key(self, task: Task) -> str:
        """A Dask key unique to this spec, so two runs on one scheduler never collide."""
        return f"cascade-{self.spec.spec_hash[:12]}-{task.name}"

    def pending(
        self, complete: Collection[StoreRegion], shards_on_disk: Collection[str]
    ) -> tuple[Task, ...]:
        """The tasks still to run, in dependency order (pure).

        A task whose store region is recorded ``complete`` is done; so is a shard whose file is
        on disk (``shards_on_disk`` holds :attr:`ShardKey.name` values), and every shard of a
        ``St_L`` whose cube region is complete, unless that ``St_L``'s evaluation is still to
        run with an error estimate: the jackknife needs the shard files, so missing ones are
        recomputed (bit-identical, from their seeds) rather than the error bars lost.
        Dependencies on finished tasks are dropped.
        """
        done_cubes = {r.St_L for r in complete if r.group == CUBE_GROUP}
        needs_shard_files = {
            t.St_L
            for t in self.tasks
            if isinstance(t, EvaluateTask) and t.error_groups and t.region not in complete
        }
        out: list[Task] = []
        for t in self.tasks:
            if isinstance(t, ShardTask):
                if t.key.name in shards_on_disk:
                    continue
                if t.St_L in done_cubes and t.St_L not in needs_shard_files:
                    continue
            elif t.region in complete:
                continue
            out.append(t)
        return tuple(out)


def reuse_cube_regions(plan: Plan, source: str, St_L: Collection[float]) -> Plan:
    """``plan`` with the exact solve of every ``St_L`` in ``St_L`` replaced by a copy of that
    region from ``source`` (pure; the caller has checked that ``source`` holds the same cube,
    complete for those ``St_L``). Evaluations then depend on the copies."""
    take = {float(s) for s in St_L}
    renamed: dict[str, str] = {}
    tasks: list[Task] = []
    for t in plan.tasks:
        if isinstance(t, ExactTask) and t.St_L in take:
            copy = CopyCubeTask(t.st_index, t.St_L, str(source), t)
            renamed[t.name] = copy.name
            tasks.append(copy)
        elif isinstance(t, EvaluateTask) and t.cascade in renamed:
            tasks.append(replace(t, cascade=renamed[t.cascade]))
        else:
            tasks.append(t)
    return replace(plan, tasks=tuple(tasks))


def combination_grid(spec: SweepSpec) -> CombinationGrid:
    """The nebula combinations a sweep evaluates, with its restrictions as a mask (pure)."""
    n = spec.nebula
    combos = CombinationGrid(
        region=n.region_model,
        alpha=n.alpha,
        F_rho=n.F_rho,
        A_ratio=n.A_ratio,
        F_beta=n.F_beta,
        thresholds=n.threshold_variants,
        rho_m=float(n.rho_m),
        drag_law=n.drag_law,
    )
    if not n.restrict:
        return combos
    # The sweep's rules never involve the threshold variant: one mask serves every variant.
    allowed = np.broadcast_to(n.allowed_mask()[..., None], combos.shape).copy()
    return replace(combos, allowed=allowed)


def budget_counts(spec: SweepSpec) -> tuple[int, int]:
    """``(inside the mass budget, evaluated)``: the nebula combinations per St_L inside the
    region's solids-mass budget, and of those the ones the spec's restrict rules allow (what
    the evaluation computes), both by :meth:`CombinationGrid.in_budget`, the model's rule."""
    combos = combination_grid(spec)
    evaluated = int(combos.in_budget().sum())
    if combos.allowed is None:
        return evaluated, evaluated
    return int(replace(combos, allowed=None).in_budget().sum()), evaluated


def make_plan(spec: SweepSpec) -> Plan:
    """Derive the plan of ``spec`` (pure): every task of both stages."""
    c = spec.cascade
    grid = c.grid
    combos = combination_grid(spec)
    tasks: list[Task] = []
    evaluations: list[Task] = []  # after every cascade task: submitted (so scheduled) later
    for i, st in enumerate(c.St_L):
        cascade: ReduceTask | ExactTask
        if c.method == "montecarlo":
            assert c.shards is not None and c.cascades is not None  # validated by the spec
            assert c.seed is not None and c.prune_level is not None
            shards = []
            recipes: list[ShardTask] = []
            for j in range(c.shards):
                n = shard_cascades(c.cascades, c.shards, j)
                if n > 0:
                    key = ShardKey(i, j)
                    shards.append(key)
                    recipes.append(
                        ShardTask(
                            key,
                            float(st),
                            n,
                            int(c.seed),
                            c.levels,
                            c.prune_level,
                            grid,
                            spec.model,
                        )
                    )
                    tasks.append(recipes[-1])
            cascade = ReduceTask(i, float(st), tuple(shards), tuple(recipes))
        else:
            cascade = ExactTask(i, float(st), c.levels, grid, spec.model, combos)
        tasks.append(cascade)
        groups: tuple[tuple[ShardKey, ...], ...] = ()
        G = c.error_groups or 1
        if c.method == "montecarlo" and G >= 2:
            groups = tuple(
                tuple(k for k in shards if error_group(k.shard_index, G) == g) for g in range(G)
            )
        in_groups = {k for g in groups for k in g}
        evaluations.append(
            EvaluateTask(
                i,
                float(st),
                grid,
                combos,
                cascade.name,
                spec.model,
                groups,
                tuple(t for t in tasks if isinstance(t, ShardTask) and t.key in in_groups),
            )
        )
    return Plan(
        spec=spec,
        grid=grid,
        St_L=tuple(float(s) for s in c.St_L),
        levels=tuple(range(1, c.levels + 1)),
        combinations=combos,
        tasks=(*tasks, *evaluations),
    )
