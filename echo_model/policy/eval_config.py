"""What `echo-eval run` evaluates (the columns and episodes of its Table I), in a module light enough for the command
line: each field's `help` is its flag's help text (cli/config_flags.dataclass_flags), so a default lives here once."""
from __future__ import annotations

from dataclasses import dataclass, field

from echo_data.sim import DEFAULT_MAX_FRAMES


@dataclass(frozen=True)
class EvalConfig:
    """tasks, evs: the columns. episodes per cell, seeded from `seed`. max_frames: step budget when the runs hold
    no demos of a task (otherwise closed_loop.BUDGET_MARGIN x their longest). requery_frames: re-ask keystep
    policies within a segment (rollout.run_keysteps). noise_scale: the policies' flow noise (rollout.PolicyPilot).
    baselines: add the planner and mean rows. pool_seeds: one table row per recipe, pooling the runs that differ
    only in their training seed."""

    tasks: tuple[str, ...]
    evs: tuple[float, ...] = field(default=(0.0, -4.0), metadata={
        "help": "exposure shift in stops; repeat (--ev 0 --ev -4)", "flag": "--ev"})
    episodes: int = field(default=25, metadata={"help": "episodes per task and EV"})
    seed: int = field(default=1000, metadata={
        "help": "evaluation seeds demo_seed(SEED, i, 0); must differ from the training datasets' seeds"})
    max_frames: int = field(default=DEFAULT_MAX_FRAMES, metadata={
        "help": "step budget for tasks the runs have no demos of (otherwise 1.5x their longest demo)"})
    baselines: bool = field(default=True, metadata={"help": "add the scripted-planner and mean-action rows"})
    requery_frames: int = field(default=0, metadata={
        "help": "keystep policies: ask again every N control steps while driving to a target (ours; 0: only at "
                "keysteps, the paper's protocol). The rows are named with it"})
    noise_scale: float = field(default=1.0, metadata={
        "help": "policy rows: the flow's starting noise times S (ours; 1: the paper's sampling, 0: every flow starts "
                "at the Gaussian's mean, one action per observation). The rows are named with it"})
    pool_seeds: bool = field(default=False, metadata={
        "help": "one row per recipe: runs trained alike but for --seed pool their episodes, and their SR gets an "
                "interval over the training runs"})

    def __post_init__(self):
        from echo_data.sim.tasks import TASKS

        unknown = [t for t in self.tasks if t not in TASKS]
        if not self.tasks or unknown:
            raise ValueError(f"--task: unknown task(s) {', '.join(unknown) or '(none given)'}; choose from "
                             f"{', '.join(TASKS)}")
        if not self.evs:
            raise ValueError("--ev: give at least one exposure shift, e.g. --ev 0 --ev -4")
        if self.requery_frames < 0:
            raise ValueError(f"--requery-frames must be >= 0 (0: ask only at keysteps), got {self.requery_frames}")
        if self.noise_scale < 0:
            raise ValueError(f"--noise-scale must be >= 0 (1: sampled, 0: deterministic), got {self.noise_scale}")
        if self.episodes < 1 or self.max_frames < 2:
            raise ValueError(f"--episodes must be >= 1 and --max-frames >= 2, got {self.episodes}, {self.max_frames}")
