"""Process-wide JAX/XLA set-up that must happen before JAX initialises its backend.

* ``XLA_FLAGS``: XLA-CPU can deadlock on the first run of a program at batch >= 256 (it compiles, then hangs
  at 0 % CPU). Disabling the concurrency-optimised scheduler fixes it, so we set that flag by default —
  unless the user already set ``XLA_FLAGS`` themselves, in which case we leave it alone.
* ``VQLOCO_CPU_DEVICES=N`` (or ``vqloco --cpu-devices N``): N forced XLA-CPU host devices, so data-parallel
  training (one shard per device) keeps more than one core busy. With the scheduler flag above one XLA-CPU
  program keeps only ~1.1 cores busy; 2 devices x 64 envs ran the stage-1 rollout 2x and a whole iteration
  1.3x faster on the 2-core dev machine (benchmarks/RESULTS.md). Added to ``XLA_FLAGS`` (the user's too)
  unless that already forces a device count.
* Persistent compilation cache: compile time dominates CPU runs, so compiled programs are cached on disk
  (``$VQLOCO_JAX_CACHE`` or ``~/.cache/vqloco/jax``; set ``VQLOCO_JAX_CACHE=off`` to disable).
* ``import mujoco.mjx`` prints a harmless "Failed to import warp" twice; :func:`import_mjx` hides it.
* Ctrl-C while the ``vqloco`` command imports JAX and MuJoCo (the first seconds of every command) ends it
  with one line and status 130 instead of a KeyboardInterrupt traceback through those imports
  (:func:`started_as_cli`); in any other program the KeyboardInterrupt is left alone.
* ``MUJOCO_GL``: MuJoCo picks its OpenGL backend when ``mujoco`` is first imported, and its Linux default
  (GLFW) needs a display. On a Linux machine with no display and no ``MUJOCO_GL`` set, we choose headless
  software rendering: ``egl`` when libEGL loads, else ``osmesa`` when libOSMesa loads (see README
  "Rendering"). A user's own ``MUJOCO_GL`` is never touched.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.abc
import importlib.util
import io
import os
import platform
import sys
from pathlib import Path

SAFE_XLA_FLAGS = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
INTERRUPTED_WHILE_STARTING = "vqloco: stopped by SIGINT while starting; nothing was written"


def started_as_cli() -> bool:
  """Whether this process is the ``vqloco`` command (the console script or ``python -m vqloco.cli``)."""
  argv = getattr(sys, "orig_argv", sys.argv)
  return any(Path(a).name == "vqloco" or a == "vqloco.cli" for a in argv[:4])
CPU_DEVICES_ENV_VAR = "VQLOCO_CPU_DEVICES"
FORCE_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def _backends_initialized() -> bool:
  if "jax" not in sys.modules:
    return False
  try:
    import jax._src.xla_bridge as xb  # noqa: PLC0415

    return bool(xb.backends_are_initialized())
  except Exception:  # pragma: no cover - private API moved
    return False


def parse_cpu_devices(value: str | int | None, where: str = CPU_DEVICES_ENV_VAR) -> int | None:
  """The forced CPU device count ``value`` (None or "" = not set).

  Raises:
    ValueError: not an integer >= 1 (the message names ``where``).
  """
  if value is None or value == "":
    return None
  try:
    count = int(value)
  except (TypeError, ValueError):
    count = 0
  if isinstance(value, bool) or count < 1 or str(count) != str(value).strip():
    raise ValueError(f"{where}: expected an integer >= 1 (forced XLA-CPU devices), got {value!r}")
  return count


def _forced_device_flag(flags: str) -> str | None:
  """The last ``--xla_force_host_platform_device_count=...`` in ``flags``, or None."""
  forced = [f for f in flags.split() if f.startswith(FORCE_DEVICES_FLAG + "=")]
  return forced[-1] if forced else None


def configure_xla_flags() -> None:
  """Sets the deadlock-avoiding XLA-CPU flag unless the user set ``XLA_FLAGS``, and the forced CPU device
  count of ``$VQLOCO_CPU_DEVICES`` (if set) unless ``XLA_FLAGS`` already forces one."""
  if _backends_initialized():
    return  # too late to influence this process
  if "XLA_FLAGS" not in os.environ:
    os.environ["XLA_FLAGS"] = SAFE_XLA_FLAGS
  count = parse_cpu_devices(os.environ.get(CPU_DEVICES_ENV_VAR))
  if count is not None and _forced_device_flag(os.environ["XLA_FLAGS"]) is None:
    os.environ["XLA_FLAGS"] = f"{os.environ['XLA_FLAGS']} {FORCE_DEVICES_FLAG}={count}".strip()


def set_cpu_devices(count: int) -> None:
  """Asks for ``count`` forced XLA-CPU devices in this process (see the module docstring).

  Raises:
    ValueError: ``count`` is not an integer >= 1.
    RuntimeError: JAX's backend is already initialised, or ``XLA_FLAGS`` forces another device count.
  """
  count = parse_cpu_devices(count, "cpu devices")
  if _backends_initialized():
    raise RuntimeError("set_cpu_devices: JAX's backend is already initialised; set "
                       f"{CPU_DEVICES_ENV_VAR}={count} before the first JAX computation instead")
  forced = _forced_device_flag(os.environ.get("XLA_FLAGS", ""))
  if forced is not None and forced != f"{FORCE_DEVICES_FLAG}={count}":
    raise RuntimeError(f"set_cpu_devices({count}): XLA_FLAGS already has {forced}")
  os.environ[CPU_DEVICES_ENV_VAR] = str(count)
  configure_xla_flags()


CACHE_SETTINGS = {  # JAX config option -> value (besides the directory)
    "jax_persistent_cache_min_compile_time_secs": 0.5,
    "jax_persistent_cache_min_entry_size_bytes": 0,
}


def configure_compilation_cache() -> None:
  """Enables JAX's persistent compilation cache in a per-user directory.

  Before JAX is imported this only sets JAX's own environment variables (``JAX_COMPILATION_CACHE_DIR``, ...,
  unless the user set them), so ``import vqloco`` does not import JAX: the exported-policy runtime
  (vqloco.deploy) runs without it. Once JAX is imported the options are set through ``jax.config``.
  """
  setting = os.environ.get("VQLOCO_JAX_CACHE", "")
  if setting.lower() in ("off", "0", "none"):
    return
  cache_dir = Path(setting) if setting else Path.home() / ".cache" / "vqloco" / "jax"
  try:
    cache_dir.mkdir(parents=True, exist_ok=True)
  except OSError:
    return
  options = {"jax_compilation_cache_dir": str(cache_dir), **CACHE_SETTINGS}
  if "jax" not in sys.modules:
    for name, value in options.items():
      os.environ.setdefault(name.upper(), str(value))
    return
  import jax  # noqa: PLC0415

  for name, value in options.items():
    jax.config.update(name, value)


# Headless OpenGL backends in order of preference: (MUJOCO_GL value, library groups it needs: one library of
# every group must load). EGL needs the GLVND loader and a vendor library (Mesa's software one, or NVIDIA's).
HEADLESS_GL_BACKENDS: tuple[tuple[str, tuple[tuple[str, ...], ...]], ...] = (
    ("egl", (("libEGL.so.1", "libEGL.so"), ("libEGL_mesa.so.0", "libEGL_nvidia.so.0"))),
    ("osmesa", (("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),)),
)


def _loads_any(libraries: tuple[str, ...]) -> bool:
  for name in libraries:
    try:
      ctypes.CDLL(name)
      return True
    except OSError:
      continue
  return False


def default_mujoco_gl() -> str | None:
  """The headless ``MUJOCO_GL`` backend this machine can load (``"egl"``, ``"osmesa"``), or None."""
  for backend, groups in HEADLESS_GL_BACKENDS:
    if all(_loads_any(group) for group in groups):
      return backend
  return None


def configure_mujoco_gl() -> None:
  """Sets ``MUJOCO_GL`` to a headless backend on Linux without a display, unless the user set it.

  Does nothing once ``mujoco`` is imported (its backend is already chosen) or when no backend loads.
  """
  if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules or platform.system() != "Linux":
    return
  if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
    return
  backend = default_mujoco_gl()
  if backend is not None:
    os.environ["MUJOCO_GL"] = backend


def _print_without_warp_noise(text: str) -> None:
  for line in text.splitlines():
    if "warp" not in line:
      print(line)


def import_mjx():
  """Imports ``mujoco.mjx`` without its "Failed to import warp" noise and returns the module."""
  if "mujoco.mjx" in sys.modules:
    return sys.modules["mujoco.mjx"]
  buffer = io.StringIO()
  with contextlib.redirect_stdout(buffer):
    import mujoco.mjx as mjx  # noqa: PLC0415
  _print_without_warp_noise(buffer.getvalue())
  return mjx


class _QuietMjxFinder(importlib.abc.MetaPathFinder):
  """Makes the first ``import mujoco.mjx`` anywhere (brax imports it too) print without the warp noise."""

  def find_spec(self, name, path, target=None):
    if name != "mujoco.mjx":
      return None
    sys.meta_path.remove(self)  # one-shot: later imports find the module in sys.modules
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
      return spec
    original = spec.loader.exec_module

    def exec_module(module):
      buffer = io.StringIO()
      with contextlib.redirect_stdout(buffer):
        original(module)
      _print_without_warp_noise(buffer.getvalue())

    spec.loader.exec_module = exec_module
    return spec


def quiet_mjx_on_import() -> None:
  """Installs the hook that silences mujoco.mjx's warp noise on its first import (imports nothing now)."""
  if "mujoco.mjx" not in sys.modules and not any(isinstance(f, _QuietMjxFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _QuietMjxFinder())
