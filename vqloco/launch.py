"""``vqloco launch``: N local processes of one vqloco command joined into one multi-process JAX run.

:func:`launch` starts ``python -m vqloco.cli COMMAND ...`` N times with the coordinator on 127.0.0.1 and
process ids 0..N-1 in the environment (vqloco.distributed reads them before JAX starts), streams every
child's stdout and stderr line by line with a ``[i]`` prefix, and watches them:

* all exit 0: the launcher exits 0;
* one exits non-zero (or is killed): the launcher prints one line naming it, stops the others (SIGTERM, then
  SIGKILL after :data:`GRACE_S` seconds; a process blocked in a collective with a dead peer never finishes
  on its own) and exits with that process's status (128 + signal when it was killed);
* SIGINT / SIGTERM to the launcher are passed on to every child, which stop together at the next iteration
  boundary (vqloco.distributed.all_agree) and save a checkpoint; the launcher exits with their status.

On Linux each child also gets SIGKILL when the launcher itself dies, so no orphan keeps a port or a core,
and, when the launcher may run on at least N CPUs, child i is pinned to the i-th of N equal, disjoint shares
of them (:func:`core_shares`): unpinned, every process's XLA thread pool spans every core, so N processes
oversubscribe the machine N times over and wait for each other at every collective (benchmarks/RESULTS.md
E26). Imports no JAX.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import IO, Callable, Sequence

from vqloco import distributed

GRACE_S = 10.0  # seconds between SIGTERM and SIGKILL for the processes still running after a failure
FORWARDED_WAIT_S = 120.0  # after a forwarded SIGINT / SIGTERM: time for the others to save their checkpoint
POLL_S = 0.2
_PR_SET_PDEATHSIG = 1


def free_port(host: str = "127.0.0.1") -> int:
  """A TCP port on ``host`` that nothing listens on now (the OS picks it)."""
  with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
    sock.bind((host, 0))
    return int(sock.getsockname()[1])


def child_environments(processes: int, port: int, base: dict[str, str] | None = None) -> list[dict[str, str]]:
  """The environment of each of ``processes`` local processes: ``base`` (default ``os.environ``) plus the
  coordinator 127.0.0.1:``port``, the process count and id, and unbuffered Python output.

  Raises:
    ValueError: ``processes`` < 1 or ``port`` outside 1-65535.
  """
  if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
    raise ValueError(f"--processes: expected an integer >= 1, got {processes!r}")
  if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
    raise ValueError(f"--port: expected an integer in 1-65535, got {port!r}")
  base = dict(os.environ if base is None else base)
  return [{**base, distributed.COORDINATOR_VAR: f"127.0.0.1:{port}", distributed.NUM_PROCESSES_VAR: str(processes),
           distributed.PROCESS_ID_VAR: str(i), "PYTHONUNBUFFERED": "1"} for i in range(processes)]


def core_shares(processes: int, cpus: Sequence[int] | None = None) -> list[list[int]] | None:
  """``processes`` equal, disjoint, contiguous shares of ``cpus`` (default: the CPUs this process may run on),
  the remainder left out; None when there are fewer CPUs than processes (then nobody is pinned)."""
  if cpus is None:
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
  cpus = sorted(cpus)
  per = len(cpus) // processes if processes > 0 else 0
  if per == 0:
    return None
  return [cpus[i * per : (i + 1) * per] for i in range(processes)]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
  try:
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
  except (OSError, AttributeError):
    pass


def _child_setup(cpus: Sequence[int] | None) -> Callable[[], None]:
  """The ``preexec_fn`` of a child: dies with the launcher, runs on ``cpus`` (None: wherever it may)."""

  def setup() -> None:  # pragma: no cover - runs in the child between fork and exec
    _die_with_parent()
    if cpus:
      os.sched_setaffinity(0, cpus)

  return setup


def _stream(source: IO[bytes], prefix: bytes, sink: IO[bytes], lock: threading.Lock) -> None:
  """Copies ``source`` to ``sink`` line by line, each line after ``prefix``."""
  for line in iter(source.readline, b""):
    with lock:
      sink.write(prefix + line if line.endswith(b"\n") else prefix + line + b"\n")
      sink.flush()
  source.close()


def status_text(code: int) -> str:
  """``"status 2"`` or ``"signal SIGKILL"`` for a ``Popen.returncode``."""
  if code < 0:
    try:
      return f"signal {signal.Signals(-code).name}"
    except ValueError:
      return f"signal {-code}"
  return f"status {code}"


def _exit_status(code: int) -> int:
  return 128 - code if code < 0 else code


def _stop(children: Sequence[subprocess.Popen], grace_s: float, terminate: bool = True) -> None:
  """SIGTERM (when ``terminate``) to every running child, SIGKILL to those still running ``grace_s`` seconds
  later."""
  for child in children:
    if terminate and child.poll() is None:
      child.send_signal(signal.SIGTERM)
  deadline = time.monotonic() + grace_s
  while time.monotonic() < deadline and None in [c.poll() for c in children]:
    time.sleep(POLL_S)
  for child in children:
    if child.poll() is None:
      child.kill()
  for child in children:
    child.wait()


def launch(
    argvs: Sequence[Sequence[str]], environments: Sequence[dict[str, str]], *, grace_s: float = GRACE_S,
    stdout: IO[bytes] | None = None, stderr: IO[bytes] | None = None, pin: bool = True,
) -> int:
  """Runs one process per ``argvs[i]`` with ``environments[i]`` and watches them (module docstring);
  ``pin``: each on its share of the CPUs (:func:`core_shares`, Linux).

  Returns:
    0 when every process exited 0, else the exit status of the first one that failed.
  """
  stdout = stdout or sys.stdout.buffer
  stderr = stderr or sys.stderr.buffer
  lock = threading.Lock()
  children: list[subprocess.Popen] = []
  threads: list[threading.Thread] = []
  forwarded: list[int] = []

  def forward(signum, _frame):
    forwarded.append(signum)
    for child in children:
      if child.poll() is None:
        child.send_signal(signum)

  main_thread = threading.current_thread() is threading.main_thread()
  previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if main_thread else {}
  for s in previous:
    signal.signal(s, forward)
  failed: tuple[int, int] | None = None
  linux = sys.platform == "linux"
  shares = core_shares(len(argvs)) if pin and linux else None
  try:
    for i, (argv, env) in enumerate(zip(argvs, environments, strict=True)):
      # Own session: a terminal's Ctrl-C reaches the launcher alone, which passes it on once (a second
      # SIGINT would stop a child at once instead of at the iteration boundary).
      child = subprocess.Popen(list(argv), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               start_new_session=True,
                               preexec_fn=_child_setup(shares and shares[i]) if linux else None)
      children.append(child)
      prefix = f"[{i}] ".encode()
      for source, sink in ((child.stdout, stdout), (child.stderr, stderr)):
        thread = threading.Thread(target=_stream, args=(source, prefix, sink, lock), daemon=True)
        thread.start()
        threads.append(thread)
    while None in [c.poll() for c in children]:  # a list, not any(): every child is polled each round
      bad = [(i, c.returncode) for i, c in enumerate(children) if c.returncode not in (None, 0)]
      if bad:
        failed = bad[0]
        break
      time.sleep(POLL_S)
    running = sum(c.poll() is None for c in children)
    if failed is None:
      bad = [(i, c.returncode) for i, c in enumerate(children) if c.returncode != 0]
      failed = bad[0] if bad else None
    elif forwarded:  # every child got the signal and is saving its checkpoint: give them time to finish
      _stop(children, FORWARDED_WAIT_S, terminate=False)
    else:
      rest = f"; stopping the {running} still running" if running else ""
      with lock:
        stderr.write(f"vqloco launch: error: process {failed[0]} of {len(children)} (pid {children[failed[0]].pid}) "
                     f"exited with {status_text(failed[1])}{rest}\n".encode())
        stderr.flush()
      _stop(children, grace_s)
  except BaseException:
    _stop(children, grace_s)
    raise
  finally:
    for s, handler in previous.items():
      signal.signal(s, handler)
    for thread in threads:
      thread.join(timeout=5.0)
  return 0 if failed is None else _exit_status(failed[1])


def launch_command(command: Sequence[str], processes: int, port: int | None = None, *,
                   grace_s: float = GRACE_S, pin: bool = True) -> int:
  """``launch`` of ``python -m vqloco.cli COMMAND ...`` on ``processes`` local processes (``port``: the
  coordinator's, default a free one; ``pin``: each on its share of the CPUs).

  Raises:
    ValueError: no command, or bad ``processes`` / ``port``.
  """
  if not command:
    raise ValueError("expected the command to run after '--', e.g. vqloco launch --processes 2 -- train-imitation ...")
  if command[0] == "launch":
    raise ValueError("the command after '--' cannot be launch itself")
  environments = child_environments(processes, free_port() if port is None else port)
  argv = [sys.executable, "-m", "vqloco.cli", *command]
  return launch([argv] * processes, environments, grace_s=grace_s, pin=pin)
