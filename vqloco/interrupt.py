"""Graceful stops of the training host loops: SIGINT / SIGTERM become a flag checked between iterations.

:func:`stop_on_signals` installs handlers (main thread only) for the duration of a ``with`` block and yields
a :class:`StopRequest`; the host loop checks it at every iteration boundary, and when it is set it saves a
checkpoint and ``summary.json`` and returns, so a stop loses no iteration and ``--resume`` continues exactly
where the run stopped. A second signal while the loop winds down raises :class:`StopNow` at once (the run
then resumes from its last periodic checkpoint, at most ``checkpoint_every`` iterations back).

:func:`signals_raise` makes SIGTERM raise :class:`StopNow` like Ctrl-C raises KeyboardInterrupt, so any
command unwinds (temporary files of atomic writes are removed) and the CLI can print one line.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import threading
from typing import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code(signum: int) -> int:
  """The shell's exit status of a process ended by ``signum``: 128 + signum (130 SIGINT, 143 SIGTERM)."""
  return 128 + int(signum)


def signal_name(signum: int) -> str:
  """``"SIGINT"``, ``"SIGTERM"``, ..."""
  return signal.Signals(signum).name


class StopNow(KeyboardInterrupt):
  """Raised by a signal that asks to stop at once; ``signum`` says which."""

  def __init__(self, signum: int):
    super().__init__(signal_name(signum))
    self.signum = int(signum)


@dataclasses.dataclass
class StopRequest:
  """Set by the first stop signal (or :meth:`request`); true once set."""

  signum: int | None = None

  def __bool__(self) -> bool:
    return self.signum is not None

  def request(self, signum: int = signal.SIGINT) -> None:
    """Asks the loop to stop at the next iteration boundary (what a signal does)."""
    if self.signum is None:
      self.signum = int(signum)

  @property
  def name(self) -> str | None:
    """The signal's name, or None when no stop was requested."""
    return None if self.signum is None else signal_name(self.signum)


def _in_main_thread() -> bool:
  return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _handlers(handler, signals=STOP_SIGNALS) -> Iterator[None]:
  if not _in_main_thread():  # Python delivers signals to the main thread only
    yield
    return
  previous = {s: signal.getsignal(s) for s in signals}
  for s in signals:
    signal.signal(s, handler)
  try:
    yield
  finally:
    for s, old in previous.items():
      signal.signal(s, old)


@contextlib.contextmanager
def stop_on_signals(signals=STOP_SIGNALS) -> Iterator[StopRequest]:
  """Within the block the first of ``signals`` sets the yielded :class:`StopRequest`; a second raises
  :class:`StopNow`. The previous handlers come back on exit."""
  request = StopRequest()

  def handler(signum, frame):  # noqa: ARG001
    if request:
      raise StopNow(signum)
    request.request(signum)

  with _handlers(handler, signals):
    yield request


def ignore_stop_signals(signals=STOP_SIGNALS) -> None:
  """Ignores ``signals`` from now on (main thread only): for a process whose work is done and saved."""
  if _in_main_thread():
    for s in signals:
      signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def signals_raise(signals=STOP_SIGNALS) -> Iterator[None]:
  """Within the block each of ``signals`` raises :class:`StopNow` (SIGINT as a KeyboardInterrupt subclass)."""

  def handler(signum, frame):  # noqa: ARG001
    raise StopNow(signum)

  with _handlers(handler, signals):
    yield
