"""The shipped pretrained skills (vqloco.pretrained): ``pretrained:NAME`` resolution and the recorded scores."""

from __future__ import annotations

import numpy as np
import pytest

from vqloco import paths, pretrained
from vqloco.training import policy_io

SHIPPED = pretrained.names()


def test_unknown_pretrained_names_are_one_clear_error():
  with pytest.raises(FileNotFoundError, match=r"pretrained:nope: no such pretrained skill set; shipped: "):
    paths.resolve_run_dir("pretrained:nope")
  with pytest.raises(FileNotFoundError, match="no such pretrained skill set"):
    policy_io.load_policy("pretrained:nope")
  with pytest.raises(ValueError, match="pretrained stage"):
    paths.resolve_run_dir("pretrained:max", stage="stage3")
  assert paths.resolve_run_dir("some/run") == paths.Path("some/run")


def test_max_is_shipped():
  assert "max" in SHIPPED, f"the shipped skills are missing from {paths.pretrained_root()}"


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_skills_load_and_score_as_recorded(name):
  """The shipped stage-1 policy loads by name and repeats its recorded randomized evaluation on the check
  clips (the evaluation protocol's randomization, 4 episodes per clip, seed 0)."""
  skills = pretrained.load(name)
  record = skills.record
  assert skills.stage1.step == record["provenance"]["iteration"]
  assert skills.stage1.run.clip_names == tuple(record["evaluation"]["meta"]["clips"])
  recorded = record["check"]["clips"]
  measured = pretrained.check_evaluation(paths.resolve_run_dir(f"pretrained:{name}"), tuple(recorded))
  assert sorted(measured) == sorted(recorded)
  for clip, row in recorded.items():
    np.testing.assert_allclose(measured[clip]["normalized_return"], row["normalized_return"], atol=0.02,
                               err_msg=clip)
    np.testing.assert_allclose(measured[clip]["success_rate"], row["success_rate"], atol=0.26, err_msg=clip)
