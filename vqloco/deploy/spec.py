"""``policy.json``: everything a robot program needs to run an exported policy, checked when read.

Layout (``format`` "vqloco.policy", ``version`` 1)::

    stage           1 (motion imitation: tracks a reference clip) or 2 (gait activation: follows a command)
    onnx            {"file", "opset", "input": {"name", "shape", "dtype"}, "outputs": [{"name", "shape", "dtype"}]}
    weights         "policy.npz" (vqloco.deploy.forward's arrays)
    observation     {"size", "slices": [vqloco.deploy.layout.ObservationSlice, ...]}
    action          {"size", "space", "scale", "prior_gain", "home_joint_angles", "units", "pd_targets"}
    joints          {"names", "actuators", "sign_to_max_urdf", "range", "velocity_limit"}
    pd              {"kp", "kd", "torque_limit", "torque_limit_range", "law"}
    rates           {"control_hz", "control_dt", "training_physics_dt", "pd_rate"}
    default_pose    {"qpos", "joint_angles", "root_height"} (the MJCF's home keyframe)
    network         {"selection", "activation", "num_codes", "latent_size", "proprio_size"}
    stage1          {"future_offsets_s", "reference_file", "clips"}           (stage 1 only)
    stage2          {"target_heights", "height_classes", "sit_height_threshold"} (stage 2 only)
    source          {"kind", "run_dir", "step", ...} where the policy came from
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Mapping

from vqloco.deploy import layout

SPEC_FORMAT = "vqloco.policy"
SPEC_VERSION = 1
SPEC_FILE = "policy.json"
ONNX_FILE = "policy.onnx"
WEIGHTS_FILE = "policy.npz"
REFERENCE_FILE = "reference.npz"
ONNX_OPSET = 17
ONNX_INPUT = "obs"
ONNX_OUTPUTS = ("action", "code")
ACTION_SPACES = ("delta_q", "delta_qdot", "absolute")
SELECTIONS = {1: "nearest_code", 2: "argmax_logits"}
PD_LAW = ("tau = clip(kp * (q_target - q) + kd * (qd_target - qd), -torque_limit, +torque_limit), recomputed "
          "from the measured q, qd at every physics step while the targets are held")
PD_TARGETS = {
    "delta_qdot": "a' = scale * action + prior_gain * ((home_q - q) / control_dt - qd); qd_target = qd + a'; "
                  "q_target = q + qd_target * control_dt",
    "delta_q": "a' = scale * action + prior_gain * (home_q - q); q_target = q + a'; qd_target = 0",
    "absolute": "a' = scale * action + prior_gain * home_q; q_target = a'; qd_target = 0",
}
REQUIRED = ("stage", "onnx", "weights", "observation", "action", "joints", "pd", "rates", "default_pose",
            "network", "source")


@dataclasses.dataclass(frozen=True)
class PolicySpec:
  """The parsed ``policy.json`` (module docstring); sections stay JSON dicts, checked in ``__post_init__``.

  Attributes:
    stage: 1 or 2.
    observation: the ordered input slices.
    sections: every other section by name (``onnx``, ``action``, ``pd``, ...).
  """

  stage: int
  observation: tuple[layout.ObservationSlice, ...]
  sections: Mapping[str, Any]

  def __post_init__(self):
    if self.stage not in (1, 2):
      raise ValueError(f"policy.json: field 'stage' must be 1 or 2, got {self.stage!r}")
    layout.check_contiguous(self.observation, self.observation_size, "policy.json observation")
    action = self.sections["action"]
    if action.get("space") not in ACTION_SPACES:
      raise ValueError(f"policy.json: field 'action.space' must be one of {ACTION_SPACES}, "
                       f"got {action.get('space')!r}")
    for key in ("scale", "prior_gain"):
      if not isinstance(action.get(key), (int, float)) or not math.isfinite(action[key]):
        raise ValueError(f"policy.json: field 'action.{key}' must be a number, got {action.get(key)!r}")
    if len(action.get("home_joint_angles", ())) != layout.NUM_JOINTS:
      raise ValueError(f"policy.json: field 'action.home_joint_angles' must hold {layout.NUM_JOINTS} angles")
    for key in ("kp", "kd", "torque_limit"):
      if not self.sections["pd"].get(key, 0) > 0:
        raise ValueError(f"policy.json: field 'pd.{key}' must be > 0, got {self.sections['pd'].get(key)!r}")
    if not self.sections["rates"].get("control_dt", 0) > 0:
      raise ValueError("policy.json: field 'rates.control_dt' must be > 0 s")
    expected = f"stage{self.stage}"
    if expected not in self.sections:
      raise ValueError(f"policy.json: a stage-{self.stage} policy needs the section '{expected}'")

  @property
  def observation_size(self) -> int:
    return int(self.sections["observation"]["size"])

  @property
  def control_dt(self) -> float:
    return float(self.sections["rates"]["control_dt"])

  @property
  def action(self) -> Mapping[str, Any]:
    return self.sections["action"]

  @property
  def pd(self) -> Mapping[str, Any]:
    return self.sections["pd"]

  @property
  def joint_names(self) -> tuple[str, ...]:
    return tuple(self.sections["joints"]["names"])

  def slice(self, name: str) -> slice:
    """``obs[..., spec.slice(name)]`` of the slice called ``name``.

    Raises:
      KeyError: no such slice (the message lists the names).
    """
    for item in self.observation:
      if item.name == name:
        return slice(item.start, item.stop)
    raise KeyError(f"no observation slice {name!r}; slices: {[s.name for s in self.observation]}")

  def to_dict(self) -> dict[str, Any]:
    out = {"format": SPEC_FORMAT, "version": SPEC_VERSION, "stage": self.stage}
    out.update({k: v for k, v in self.sections.items() if k != "observation"})
    out["observation"] = {**self.sections["observation"], "slices": [s.to_dict() for s in self.observation]}
    return out

  @classmethod
  def from_dict(cls, values: Mapping[str, Any], where: str = SPEC_FILE) -> "PolicySpec":
    """Parses :meth:`to_dict`'s layout; ValueError names the file and the missing or bad field."""
    if values.get("format") != SPEC_FORMAT:
      raise ValueError(f"{where}: field 'format' is {values.get('format')!r}, expected {SPEC_FORMAT!r} "
                       "(not a vqloco exported policy)")
    if values.get("version") != SPEC_VERSION:
      raise ValueError(f"{where}: version {values.get('version')!r}, this vqloco reads version {SPEC_VERSION}")
    missing = [k for k in REQUIRED if k not in values]
    if missing:
      raise ValueError(f"{where}: missing field(s) {missing}")
    obs = values["observation"]
    if not isinstance(obs, Mapping) or "slices" not in obs or "size" not in obs:
      raise ValueError(f"{where}: field 'observation' must hold 'size' and 'slices'")
    slices = tuple(layout.ObservationSlice.from_dict(s, f"{where} observation.slices[{i}]")
                   for i, s in enumerate(obs["slices"]))
    sections = {k: v for k, v in values.items() if k not in ("format", "version", "stage")}
    sections["observation"] = {k: v for k, v in obs.items() if k != "slices"}
    try:
      return cls(stage=int(values["stage"]), observation=slices, sections=sections)
    except ValueError as err:
      raise ValueError(f"{where}: {err}".replace("policy.json: ", "")) from err


def read_spec(export_dir: str | Path) -> PolicySpec:
  """Reads ``export_dir/policy.json``.

  Raises:
    FileNotFoundError: no such directory or file.
    ValueError: not JSON, or not a valid spec (the message names the field).
  """
  path = Path(export_dir) / SPEC_FILE
  if not Path(export_dir).is_dir():
    raise FileNotFoundError(f"exported policy directory not found: {export_dir}")
  if not path.is_file():
    raise FileNotFoundError(f"{path} not found (make one with `vqloco export RUN_DIR --out {export_dir}`)")
  try:
    values = json.loads(path.read_text())
  except json.JSONDecodeError as err:
    raise ValueError(f"{path}: not JSON ({err})") from err
  if not isinstance(values, Mapping):
    raise ValueError(f"{path}: expected a JSON object")
  return PolicySpec.from_dict(values, str(path))
