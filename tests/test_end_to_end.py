"""The end-to-end demo's config checks and summary (the whole story runs in `vqloco demo`; ~8 min)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vqloco import end_to_end as story
from vqloco.commands import stick_rollout


@pytest.mark.parametrize("kwargs, message", [
    ({"minutes": 0}, "minutes must be > 0"),
    ({"stage1_fraction": 1.5}, "stage1_fraction must be in"),
    ({"stage1_fraction": 0.6, "stage2_fraction": 0.5}, "must leave time"),
])
def test_bad_story_config(kwargs, message):
  with pytest.raises(ValueError, match=message):
    story.StoryConfig(**kwargs)


def test_summary_markdown_from_a_recorded_demo():
  """The markdown of the committed 10-minute demo's summary.json names every number it reports."""
  path = Path(__file__).resolve().parents[1] / "experiments" / "results" / "demo" / "summary.json"
  summary = json.loads(path.read_text())
  text = story._markdown(summary)  # noqa: SLF001
  s1, s2 = summary["stage1"], summary["stage2"]
  assert f"{s1['mean_normalized_return']:.3f}" in text and f"{s2['mean_context_reward']:.3f}" in text
  assert text.count("\n| ") == len(s1["per_clip"]) + 2  # header, separator and one row per clip
  assert f"perplexity {s1['perplexity']:.3f}" in text and stick_rollout.fall_text(summary["stick"]["fell_at_s"]) in text
