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


@pytest.mark.parametrize("name", [n for n in SHIPPED if "stage2" in pretrained.read_record(n)])
def test_shipped_stage2_loads_over_its_own_stage1(name):
  """A shipped stage-2 policy loads by name (``pretrained.load``, ``pretrained:NAME`` for stage-2 commands),
  was trained over the same skill set's shipped stage 1, and its record holds the protocol's headline keys."""
  skills = pretrained.load(name)
  record = skills.record["stage2"]
  assert skills.stage2 is not None and skills.stage2.step == record["provenance"]["iteration"]
  assert skills.stage2.run.stage1["run_dir"] == f"pretrained:{name}"
  assert skills.stage2.run.stage1["step"] == skills.stage1.step
  assert paths.resolve_run_dir(f"pretrained:{name}", "stage2").name == "stage2"
  evaluation = record["evaluation"]
  # "protocol": the paper's randomization whatever the run trained with; records shipped before 2026-12-25 say
  # "as trained", which was the same draws only where the run trained under the protocol's randomization.
  assert "nominal" in evaluation and evaluation["meta"]["randomization"] in ("protocol", "as trained")
  if evaluation["meta"]["randomization"] == "as trained":
    from vqloco.training import evaluate  # noqa: PLC0415

    assert evaluate.trained_under_protocol(skills.stage2.run.env.randomization, skills.stage2.run.env.robot)
  for key in ("mean_velocity_tracking_reward", "mean_velocity_tracking_reward_le_1_5", "height_apex", "stick"):
    assert key in evaluation and key in evaluation["nominal"], key
  from vqloco import play  # noqa: PLC0415
  from vqloco.deploy import spec as spec_lib  # noqa: PLC0415

  shipped = play.shipped_export(f"pretrained:{name}", 2)
  if shipped is not None:  # play's prebuilt export is the shipped stage-2 policy's
    spec = spec_lib.read_spec(shipped)
    assert spec.stage == 2 and spec.sections["source"]["step"] == skills.stage2.step
    assert spec.sections["source"]["run_dir"] == f"pretrained:{name}"  # valid wherever vqloco is installed
    assert play.resolve_export(f"pretrained:{name}", 2) == shipped
    from vqloco.deploy import load_exported  # noqa: PLC0415
    from vqloco.sim2sim import compare  # noqa: PLC0415

    assert compare.source_run(load_exported(shipped), None) == paths.resolve_run_dir(f"pretrained:{name}", "stage2")
