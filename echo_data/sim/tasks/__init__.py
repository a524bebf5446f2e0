"""The six tasks, by name."""
from __future__ import annotations

from echo_data.sim.tasks.base import PoseRange, Task
from echo_data.sim.tasks.fridge import FridgeTask
from echo_data.sim.tasks.laptop import LaptopTask
from echo_data.sim.tasks.picture_frame import PictureFrameTask
from echo_data.sim.tasks.plants import PlantsTask
from echo_data.sim.tasks.toilet import ToiletTask
from echo_data.sim.tasks.umbrella import UmbrellaTask

TASKS: dict[str, type[Task]] = {
    t.name: t for t in (LaptopTask, ToiletTask, FridgeTask, UmbrellaTask, PictureFrameTask, PlantsTask)
}


def make_task(name: str) -> Task:
    """A fresh task instance; raises KeyError naming the known tasks."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; known: {', '.join(TASKS)}")
    return TASKS[name]()


def task_table() -> list[str]:
    """Printable lines describing every task (what `echo-data tasks` shows)."""
    lines = []
    for name, cls in TASKS.items():
        task = cls()
        lines.append(f"{name:<9}{task.num_keysteps} keysteps  \"{task.instruction}\"")
        lines.append(f"{'':<9}success: {task.success_rule}")
        for obj, r in task.ranges.items():
            lines.append(f"{'':<9}{obj} pose: {r.describe()}")
    return lines


__all__ = ["TASKS", "PoseRange", "Task", "make_task", "task_table"]
