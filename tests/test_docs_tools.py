"""The docs build's docstring rewriter (docs/griffe_rst.py): reST habits of vqloco's docstrings -> Markdown."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("griffe")  # the docs extra (part of dev)

_PATH = Path(__file__).resolve().parent.parent / "docs" / "griffe_rst.py"
_SPEC = importlib.util.spec_from_file_location("griffe_rst", _PATH)
griffe_rst = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(griffe_rst)


def test_roles_become_code_spans():
  text = "Calls :func:`make_env` and :class:`~vqloco.robot.RobotModel`, see :data:`GAITS`."
  assert griffe_rst.to_markdown(text) == "Calls `make_env` and `vqloco.robot.RobotModel`, see `GAITS`."


def test_simple_table_becomes_one_fenced_block_kept_as_written():
  text = "Layout:\n\n====  ====\nkey   size\n====  ====\na     3\nb     4\n====  ====\n\nAfter."
  lines = griffe_rst.to_markdown(text).split("\n")
  assert lines[2] == "```text" and lines[9] == "```" and lines[-1] == "After."
  assert lines[3:9] == ["====  ====", "key   size", "====  ====", "a     3", "b     4", "====  ===="]


def test_indented_usage_block_is_fenced_but_google_sections_are_not():
  usage = "The command.\n\n  vqloco demo [--minutes M]\n  vqloco render [--gif]\n\nEnd."
  assert griffe_rst.to_markdown(usage).split("\n") == [
      "The command.", "", "  ```text", "  vqloco demo [--minutes M]", "  vqloco render [--gif]", "  ```", "",
      "End."]
  google = "Summary.\n\nArgs:\n  x: the input.\n\n  y: more.\n\nReturns:\n  z."
  assert griffe_rst.to_markdown(google) == google  # entries under a section header stay as griffe parses them
