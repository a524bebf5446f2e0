"""Worker processes that run one function over many tasks and know which task each of them is running.

multiprocessing.Pool loses a task whose worker dies (the out-of-memory killer, a SIGKILL) and then waits for it
forever. Here every worker has its own pipe: the parent waits on the pipes and on the processes themselves, so a
death is seen at once and reported with the task it interrupted, while the other workers go on. A worker ignores
Ctrl-C (the terminal sends it to the whole process group), also while it starts; the parent, on KeyboardInterrupt
or any error, stops every worker before it returns. A worker whose parent dies sees its pipe close and exits after its current task.
"""
from __future__ import annotations

import contextlib
import signal
import threading
import traceback
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Callable, Iterable, Iterator

_STOP = None


@dataclass(frozen=True)
class WorkerDied:
    """The worker running `task` ended without a result: exitcode < 0 is the signal that ended it."""

    task: Any
    exitcode: int | None

    def how(self) -> str:
        if self.exitcode is not None and self.exitcode < 0:
            name = signal.Signals(-self.exitcode).name
            return f"killed by {name}" + (", as the out-of-memory killer does" if name == "SIGKILL" else "")
        return f"ended with exit code {self.exitcode}"


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker (its __cause__ in the parent)."""

    def __str__(self) -> str:
        return self.args[0]


@contextlib.contextmanager
def _ctrl_c_ignored_by_new_processes() -> Iterator[None]:
    """Ignore Ctrl-C while a worker is started: a new process keeps an ignored signal, so it is not interrupted
    while it imports, before _worker_main ignores it itself. (A Ctrl-C in these few milliseconds is lost; the
    signal mask would not do: the child does not inherit it.)"""
    main = threading.current_thread() is threading.main_thread()
    before = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, before)


_to_parent = None  # in a worker: its pipe, for tell_parent


def tell_parent(note: Any) -> None:
    """From inside a task running in a worker: hand `note` to the parent's on_note (progress, say), at once."""
    _to_parent.send(("note", note))


def _worker_main(conn, init: Callable, initargs: tuple, fn: Callable) -> None:
    global _to_parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _to_parent = conn
    try:
        init(*initargs)
        while True:
            try:
                task = conn.recv()
            except EOFError:  # the parent is gone
                return
            if task is _STOP:
                return
            conn.send(("ok", fn(task)))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
        text = traceback.format_exc()
        try:
            conn.send(("error", exc, text))
        except OSError:  # the parent is gone
            return
        except Exception:  # noqa: BLE001 - an exception that does not pickle goes back as its text
            try:
                conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}"), text))
            except OSError:
                return


class _Worker:
    def __init__(self, ctx, init: Callable, initargs: tuple, fn: Callable):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, init, initargs, fn), daemon=True)
        self.process.start()
        child.close()
        self.task: Any = None

    def stop(self, force: bool) -> None:
        if self.conn.closed:
            return
        if force and self.process.is_alive():
            self.process.terminate()
        else:
            try:
                self.conn.send(_STOP)
            except (BrokenPipeError, OSError):
                pass
        self.process.join(timeout=None if not force else 10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def run_tasks(ctx, workers: int, init: Callable, initargs: tuple, fn: Callable, tasks: Iterable,
              on_note: Callable[[Any], None] = lambda note: None) -> Iterator[tuple[Any, Any]]:
    """(task, fn(task)) for every task as workers finish them, each worker having run init(*initargs) once; the
    result is a WorkerDied where the worker died. An exception in a worker stops all of them and is raised here,
    with the worker's traceback as its cause. What a task sends with tell_parent goes to on_note as it comes."""
    todo = deque(tasks)
    busy: list[_Worker] = []
    started: list[_Worker] = []
    clean = False

    def assign(worker: _Worker | None) -> None:
        """Give the next task to `worker` (a new one if None); a worker that died meanwhile is replaced."""
        while todo:
            if worker is None:
                with _ctrl_c_ignored_by_new_processes():
                    worker = _Worker(ctx, init, initargs, fn)
                started.append(worker)
            worker.task = todo.popleft()
            try:
                worker.conn.send(worker.task)
            except (BrokenPipeError, OSError):  # it died after its last result: the task never started
                todo.appendleft(worker.task)
                worker.stop(force=True)
                worker = None
                continue
            busy.append(worker)
            return
        if worker is not None:
            worker.stop(force=False)

    try:
        for _ in range(min(workers, len(todo))):
            assign(None)
        while busy:
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for worker in list(busy):
                dead = worker.process.sentinel in ready
                message = None
                if worker.conn in ready or dead:
                    try:
                        while worker.conn.poll():
                            message = worker.conn.recv()
                            if message[0] != "note":
                                break
                            on_note(message[1])
                            message = None
                    except (EOFError, OSError):
                        message = None
                if message is None and not dead:
                    continue
                if message is not None and message[0] == "error":
                    _, exc, text = message
                    raise exc from RemoteTraceback(text)
                busy.remove(worker)
                yield worker.task, (message[1] if message is not None else WorkerDied(worker.task, _exitcode(worker)))
                if dead:
                    worker.stop(force=True)
                    worker = None
                assign(worker)
        clean = True
    finally:
        for worker in started:
            worker.stop(force=not clean)


def _exitcode(worker: _Worker) -> int | None:
    worker.process.join()
    return worker.process.exitcode
