"""Worker processes: a worker that dies is reported with its task at once, the others go on, errors come back as
raised, and nothing is left running."""
import multiprocessing
import pickle
import signal
import time

import pytest

from echo_data.pipeline.workers import WorkerDied, run_tasks
from echo_data.store import DatasetError, StageConflict
from tests.echo_data.pipeline.worker_tasks import init, square_or_die


@pytest.fixture(scope="module")
def ctx():
    return multiprocessing.get_context("spawn")


def test_a_dead_worker_names_its_task_and_the_others_finish(ctx):
    start = time.monotonic()
    results = dict(run_tasks(ctx, 2, init, (10,), square_or_die, range(8)))
    assert time.monotonic() - start < 60  # no hang
    assert sorted(results) == list(range(8))
    died = results.pop(3)
    assert isinstance(died, WorkerDied) and died.task == 3 and died.exitcode == -signal.SIGKILL
    assert died.how() == "killed by SIGKILL, as the out-of-memory killer does"
    assert {task: value for task, (value, _) in results.items()} == {t: t * t + 10 for t in results}
    assert len({pid for _, pid in results.values()}) >= 2  # a replacement took over after the death
    assert not multiprocessing.active_children()


def test_an_error_in_a_worker_is_raised_as_itself_and_every_worker_stops(ctx):
    with pytest.raises(ValueError, match="task -1 cannot be done") as caught:
        list(run_tasks(ctx, 2, init, (0,), square_or_die, [-1, 1, 2]))
    assert "Traceback" in str(caught.value.__cause__)
    assert not multiprocessing.active_children()
    results = run_tasks(ctx, 2, init, (0,), square_or_die, [1, 2, 4, 5, 6])  # a caller that stops early
    next(results)
    results.close()
    assert not multiprocessing.active_children()


def test_dataset_errors_cross_process_boundaries_whole():
    for exc in (DatasetError("a/b", "is bad", "fix it"), StageConflict("c", "differs")):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc) and back.fix == exc.fix


def test_notes_from_a_task_reach_the_parent_before_its_result(ctx):
    from tests.echo_data.pipeline.worker_tasks import count_aloud

    notes = []
    seen_before_result = {}
    for task, result in run_tasks(ctx, 2, init, (0,), count_aloud, [3, 5, 2], on_note=notes.append):
        seen_before_result[task] = sorted(i for t, i in notes if t == task)
        assert result == task
    assert seen_before_result == {t: list(range(1, t + 1)) for t in (3, 5, 2)}
