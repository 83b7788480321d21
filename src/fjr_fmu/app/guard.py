"""How ``fjr-cosim run`` ends when the run is not let finish (issue 23, item 4).

- Ctrl-C and SIGTERM set a flag the master reads between steps. Raising
  from the handler would raise inside whatever FMU code runs at that
  moment (pythonfmu FMUs share our interpreter), which the FMU reports as
  fmi2Fatal. The run then ends cleanly: rows kept, FMUs terminated,
  temporary folders removed.
- A step that never returns never reads the flag (and Python runs its
  handlers only when the main thread is back in Python), so the signals
  also go to a pipe (``signal.set_wakeup_fd``) that a thread of its own
  watches: a second Ctrl-C, or a SIGTERM that the run has not ended
  within :data:`GRACE` seconds of, ends the process at once with exit 130,
  after the rows so far are written and the results file marked
  incomplete (the ``keep`` of :meth:`RunGuard.watching`).
- An FMU that calls exit() or crashes inside one of its calls: the
  library's native/guard.c, armed during the run, writes one line naming
  the component and the step's time; after exit() the rows are kept the
  same way and the process ends with code 70 (an atexit hook in C: exit()
  runs no Python), a crash goes on to the handler it had before. Without
  the compiled library (no C compiler) only the signals are guarded. An
  FMU that calls ``_exit`` (or Python's os._exit) passes every hook.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
from typing import Callable

GRACE = 3.0                  # s a SIGTERM waits for the step in progress
INTERRUPTED = 130            # 128 + SIGINT, as a shell reports Ctrl-C
_END = 0                     # the byte that ends the watching thread


class RunGuard:
    """The signal handlers of one run; call it to ask whether a stop was
    requested; :meth:`restore` when the run is over."""

    def __init__(self, say: Callable[[str], None]):
        self.requested, self.say = False, say
        self.keep: Callable[[str], None] | None = None
        self.finished = threading.Event()
        self._ending = threading.Lock()
        self.previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self.previous_fd = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, name="run-guard", daemon=True).start()

    def _handle(self, signum, frame):
        self.requested = True

    def __call__(self) -> bool:
        return self.requested

    def _watch(self) -> None:
        """The signals as they come, whatever the main thread does."""
        interrupts = 0
        while (got := os.read(self._read, 64)) and _END not in got:
            for signum in got:
                if signum == signal.SIGINT:
                    interrupts += 1
                    if interrupts >= 2:
                        self._end_now("a second Ctrl-C")
                elif signum == signal.SIGTERM:
                    timer = threading.Timer(GRACE, self._end_now,
                                            (f"SIGTERM, and the step in progress did not "
                                             f"return within {GRACE:g} s",))
                    timer.daemon = True          # a run that ends meanwhile does not wait for it
                    timer.start()
        os.close(self._read)
        os.close(self._write)

    def _end_now(self, why: str) -> None:
        """End the process at once, the rows so far kept (unless the run
        is over: then it ends by itself)."""
        if self.finished.is_set() or not self._ending.acquire(blocking=False):
            return
        self.say(f"{why}: ending at once")
        keep = self.keep
        if keep is not None:
            try:
                keep(why)
            except BaseException as e:           # the exit code still says interrupted
                self.say(f"the rows so far could not be kept: {e}")
        os._exit(INTERRUPTED)

    @contextlib.contextmanager
    def watching(self, execution, keep: Callable[[str], None]):
        """During ``execution.run``: ``keep(why)`` hands the rows so far to
        the results and closes them as incomplete, should the process end
        from outside (signals) or from inside an FMU (native/guard.c)."""
        from ..native import kernels
        lib = kernels()
        hook = ctypes.CFUNCTYPE(None)(lambda: keep("an FMU ended the process (exit)"))
        names = [n.encode() for n in execution.stepping_names()]
        table = (ctypes.c_char_p * len(names))(*names)
        armed = lib is not None and not _arm(lib, execution, table, hook)
        self.keep = keep
        try:
            yield
        finally:
            self.keep = None
            if armed:
                lib.fjr_guard_disarm()

    def restore(self) -> None:
        self.finished.set()
        signal.set_wakeup_fd(self.previous_fd)
        for s, handler in self.previous.items():
            signal.signal(s, handler)
        os.write(self._write, bytes([_END]))


def _arm(lib, execution, names, hook) -> int:
    """native/guard.c armed on the run's position; 0 if it is."""
    arm = lib.fjr_guard_arm
    arm.restype = ctypes.c_int
    arm.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                    ctypes.c_void_p]
    at = execution.at
    if not isinstance(at, ctypes.Structure):
        return 1
    _alive[:] = [names, hook, at]              # what C points to, while armed
    return arm(ctypes.addressof(at), ctypes.addressof(names), execution.t0, execution.h,
               ctypes.cast(hook, ctypes.c_void_p))


_alive: list = []
