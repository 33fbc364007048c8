"""Process set-up: forced XLA-CPU device count from VQLOCO_CPU_DEVICES / --cpu-devices."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vqloco import _runtime

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, **env_changes: str | None) -> subprocess.CompletedProcess:
  env = dict(os.environ)
  env.pop("XLA_FLAGS", None)
  env.pop(_runtime.CPU_DEVICES_ENV_VAR, None)
  for key, value in env_changes.items():
    if value is not None:
      env[key] = value
  env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
  return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                        timeout=120)


PRINT_DEVICES = "import vqloco, jax, os; print(jax.device_count(), os.environ['XLA_FLAGS'])"


def test_parse_cpu_devices_accepts_counts_and_names_the_setting_on_bad_values():
  assert _runtime.parse_cpu_devices(None) is None and _runtime.parse_cpu_devices("") is None
  assert _runtime.parse_cpu_devices("2") == 2 and _runtime.parse_cpu_devices(4) == 4
  for bad in ("0", "-1", "two", "1.5", 0):
    with pytest.raises(ValueError, match="VQLOCO_CPU_DEVICES: expected an integer >= 1"):
      _runtime.parse_cpu_devices(bad)


def test_env_var_forces_cpu_devices_and_keeps_the_safe_scheduler_flag():
  proc = _python(PRINT_DEVICES, VQLOCO_CPU_DEVICES="2")
  assert proc.returncode == 0, proc.stderr[-2000:]
  count, flags = proc.stdout.strip().split(" ", 1)
  assert count == "2"
  assert _runtime.SAFE_XLA_FLAGS in flags and "--xla_force_host_platform_device_count=2" in flags
  default = _python(PRINT_DEVICES)
  assert default.returncode == 0 and default.stdout.split()[0] == "1"  # opt-in only


def test_user_xla_flags_keep_their_own_device_count():
  proc = _python(PRINT_DEVICES, VQLOCO_CPU_DEVICES="2", XLA_FLAGS="--xla_force_host_platform_device_count=3")
  assert proc.returncode == 0, proc.stderr[-2000:]
  assert proc.stdout.split()[0] == "3"


def test_bad_env_var_fails_at_import_with_a_clear_message():
  proc = _python("import vqloco", VQLOCO_CPU_DEVICES="lots")
  assert proc.returncode != 0
  assert "VQLOCO_CPU_DEVICES: expected an integer >= 1" in proc.stderr


def test_set_cpu_devices_before_and_after_jax_starts():
  code = (
      "from vqloco import _runtime\n"
      "_runtime.set_cpu_devices(2)\n"
      "import jax\n"
      "print(jax.device_count())\n"
      "try:\n"
      "  _runtime.set_cpu_devices(2)\n"
      "except RuntimeError as err:\n"
      "  print('late:', err)\n"
  )
  proc = _python(code)
  assert proc.returncode == 0, proc.stderr[-2000:]
  lines = proc.stdout.strip().splitlines()
  assert lines[0] == "2"
  assert lines[1].startswith("late: set_cpu_devices: JAX's backend is already initialised")


def test_cli_cpu_devices_option_reaches_the_backend():
  code = (  # a command that fails fast (missing run) after the option was applied
      "from vqloco import cli\n"
      "rc = cli.main(['--cpu-devices', '2', 'evaluate-gait', 'no_such_run', '--json', 'x.json'])\n"
      "import jax\n"
      "print(rc, jax.device_count())\n"
  )
  proc = _python(code)
  assert proc.returncode == 0, proc.stderr[-2000:]
  assert proc.stdout.split() == ["2", "2"]
  bad = _python("import sys\nfrom vqloco import cli\nsys.exit(cli.main(['--cpu-devices', '0', 'demo', '--stand']))")
  assert bad.returncode == 2 and "cpu devices: expected an integer >= 1" in bad.stderr
