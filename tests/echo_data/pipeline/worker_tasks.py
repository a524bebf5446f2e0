"""Tasks for the worker tests, in a module that imports nothing heavy (every spawned worker imports it)."""
import os
import signal


def init(offset):
    os.environ["TEST_OFFSET"] = str(offset)


def square_or_die(task):
    """Dies by SIGKILL on task 3 (as the out-of-memory killer would), raises on task -1."""
    if task == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    if task == -1:
        raise ValueError("task -1 cannot be done")
    return task * task + int(os.environ["TEST_OFFSET"]), os.getpid()


def count_aloud(task):
    """Tells the parent 1..task while it works, then returns task."""
    from echo_data.pipeline.workers import tell_parent

    for i in range(1, task + 1):
        tell_parent((task, i))
    return task
