"""A griffe extension that lets vqloco's docstrings render as Markdown in the API reference.

The docstrings are Google style with a few reStructuredText habits: roles (``:func:`make_env```), simple
tables framed by ``====`` rules, and indented usage or code blocks. mkdocstrings reads Markdown, where a role
shows as literal text, a table collapses into one paragraph and ``[--minutes M] [--resume]`` reads as a
reference-style link. This extension rewrites each docstring before it is parsed:

* ``:role:`name``` -> ```name``` (the leading ``~`` of a shortened reference is dropped);
* a simple table (a ``====  ====`` rule, rows, rules) -> a fenced text block, kept as written;
* a block of lines indented more than its paragraph, after a blank line and not under a Google section
  header or a list item -> a fenced text block (usage lines, examples).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|data|meth|attr|mod|obj|exc|const):`~?([^`]+)`")
RULE = re.compile(r"^\s*=+(\s+=+)+\s*$")
SECTION = re.compile(r"^\s*[A-Z][A-Za-z ]*:\s*$")
BULLET = re.compile(r"^\s*([*+-]|\d+[.)])\s")


def _indent(line: str) -> int:
  return len(line) - len(line.lstrip(" "))


def _fence(lines: list[str], indent: int) -> list[str]:
  pad = " " * indent
  return [pad + "```text", *[pad + ln[indent:] if ln.strip() else "" for ln in lines], pad + "```"]


def _tables(lines: list[str]) -> list[str]:
  """Simple reST tables (three rules: top, under the header, bottom) as fenced blocks."""
  out, i = [], 0
  while i < len(lines):
    if RULE.match(lines[i]):
      rules = [i]
      j = i + 1
      while j < len(lines) and lines[j].strip() and len(rules) < 3:
        if RULE.match(lines[j]):
          rules.append(j)
        j += 1
      if len(rules) == 3:
        out += _fence(lines[i : rules[2] + 1], _indent(lines[i]))
        i = rules[2] + 1
        continue
    out.append(lines[i])
    i += 1
  return out


def _indented_blocks(lines: list[str]) -> list[str]:
  """Indented blocks that Markdown would join into a paragraph, as fenced blocks."""
  out, i, fenced = [], 0, False
  while i < len(lines):
    line = lines[i]
    if line.lstrip().startswith("```"):
      fenced = not fenced
    if fenced or not line.strip() or i == 0 or lines[i - 1].strip():
      out.append(line)
      i += 1
      continue
    # line follows a blank line: the block's context is the last non-blank line before it
    prev = next((ln for ln in reversed(lines[:i]) if ln.strip()), "")
    base = _indent(prev)
    if (_indent(line) >= base + 2 and not BULLET.match(line) and not SECTION.match(prev)
        and not BULLET.match(prev) and not prev.rstrip().endswith("```")):
      j = i
      while j < len(lines) and (not lines[j].strip() or _indent(lines[j]) >= _indent(line)):
        j += 1
      while j > i and not lines[j - 1].strip():
        j -= 1
      out += _fence(lines[i:j], _indent(line))
      i = j
      continue
    out.append(line)
    i += 1
  return out


def to_markdown(text: str) -> str:
  """A vqloco docstring rewritten as Markdown (module docstring)."""
  lines = ROLE.sub(r"`\1`", text).split("\n")
  return "\n".join(_indented_blocks(_tables(lines)))


class RestToMarkdown(griffe.Extension):
  """Rewrites every loaded docstring with :func:`to_markdown`."""

  def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
    if obj.docstring is not None:
      obj.docstring.value = to_markdown(obj.docstring.value)
