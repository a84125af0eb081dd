"""One object served in a worker process over a pipe: the protocol shared by the per-copy
adapter's worker processes (:mod:`baselines.training.sb3_vec_env`) and the vector env's blocks
(:mod:`baselines.training.sb3_vector`).

The parent sends ``(command, data)``; the worker answers ``("ok", result)`` or ``("error",
exception)`` and keeps serving after an error; ``"close"`` ends it.  The first answer is the
``hello`` of the object's construction (or the error that prevented it).  A handler may answer
with :class:`Background`: the answer goes back at once and the worker works on its own until
the next command (the vector env's blocks draw their copies' next maps while PPO updates).
"""

from __future__ import annotations

from typing import Any, Callable


class Background:
    """A handler's answer that also asks for work while the parent is away: :func:`serve`
    answers ``value`` at once, then calls ``work()`` (one short unit; True while there is more)
    until the next command arrives, which then waits for one unit at most.  If a unit raises,
    the next command is not run: its answer is that error (as if the command had raised)."""

    __slots__ = ("value", "work")

    def __init__(self, value: Any, work: Callable[[], bool]) -> None:
        self.value, self.work = value, work


def serve(remote, parent_remote, build: Callable[[], tuple[Any, Any]],
          handle: Callable[[Any, str, Any], Any]) -> None:
    """The worker's loop: ``build() -> (obj, hello)``, then ``handle(obj, cmd, data)`` per command
    until ``"close"``; ``obj.close()`` at the end."""
    parent_remote.close()
    obj = None
    try:
        obj, hello = build()
        remote.send(("ok", hello))
        while True:
            cmd, data = remote.recv()
            if cmd == "close":
                break
            try:
                answer = handle(obj, cmd, data)
            except Exception as exc:  # report to the parent, keep serving
                remote.send(("error", exc))
                continue
            if not isinstance(answer, Background):
                remote.send(("ok", answer))
                continue
            remote.send(("ok", answer.value))
            try:
                while not remote.poll() and answer.work():
                    pass
            except Exception as exc:  # nobody asked: the error answers the next command instead
                cmd, data = remote.recv()
                remote.send(("error", exc))
                if cmd == "close":
                    break
    except KeyboardInterrupt:
        pass
    except Exception as exc:
        try:
            remote.send(("error", exc))
        except Exception:
            pass
    finally:
        if obj is not None:
            obj.close()
        remote.close()


class WorkerHandle:
    """The parent's end: a daemon process running ``target(work_remote, parent_remote, *args)``
    (a module-level function calling :func:`serve`).  :attr:`hello` is the worker's first
    answer; ``label`` names the owner in the error raised when the worker dies."""

    def __init__(self, ctx, target, args: tuple, label: str) -> None:
        self.label = label
        self.remote, work_remote = ctx.Pipe()
        self.process = ctx.Process(target=target, args=(work_remote, self.remote, *args), daemon=True)
        self.process.start()
        work_remote.close()
        self.waiting = False
        self.hello = self.recv()

    def send(self, cmd, data=None) -> None:
        self.remote.send((cmd, data))
        self.waiting = True

    def recv_status(self):
        """(status, result) of the last command: ("ok", value) or ("error", exception)."""
        self.waiting = False
        try:
            return self.remote.recv()
        except EOFError:
            return "error", RuntimeError(f"{self.label}: a worker process died (see its error output above)")

    def recv(self):
        status, out = self.recv_status()
        if status == "error":
            raise out
        return out

    def request(self, cmd, data=None):
        self.send(cmd, data)
        return self.recv()

    def close(self) -> None:
        try:
            if self.waiting:
                self.remote.recv()
            self.remote.send(("close", None))
        except (BrokenPipeError, EOFError, OSError):
            pass
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
