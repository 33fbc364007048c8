"""Retargeting: IK parity and recovery, floor and joint limits, pinning and ballistic flight by hand,
the quality report by hand, the synthetic library and the real dog clips end to end, files, plots."""

from __future__ import annotations

import dataclasses
import json
import time

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vqloco.motion import builtin, ik, keypoints as kp_lib, kinematics as kin, labels, plot
from vqloco.motion import retarget as rt
from vqloco.motion import synthetic as syn


@pytest.fixture(scope="module")
def retargeter(robot):
  return rt.make_retargeter(robot)


def trunk_feet(retargeter, q: np.ndarray) -> np.ndarray:
  return np.asarray(kin.foot_positions_in_trunk(retargeter.fk, jnp.asarray(q, jnp.float32)), np.float64)


def smooth_joint_trajectory(num: int, seed: int = 0) -> np.ndarray:
  """[num, 12] joint angles around home: hip +-0.3, thigh +-0.6, knee +-0.6 rad (knee stays < -0.5)."""
  rng = np.random.default_rng(seed)
  t = np.arange(num)[:, None] / 60.0
  amp = np.array([0.3, 0.6, 0.6] * 4)
  q = np.array([0.0, 0.9, -1.7] * 4) + amp * np.sin(2 * np.pi * rng.uniform(0.5, 2.0, 12) * t + rng.uniform(0, 6, 12))
  return q


# ------------------------------------------------------------------------------------------- IK


def test_leg_chains_match_mujoco(retargeter, robot):
  # Foot centres and their Jacobians against MuJoCo C (mj_kinematics, mj_jac) with the trunk at the origin.
  q = smooth_joint_trajectory(6)
  feet, jac = ik.leg_fk_and_jacobian(ik.make_leg_chains(retargeter.fk), jnp.asarray(q, jnp.float32))
  model, data = robot.model, mujoco.MjData(robot.model)
  jacp = np.zeros((3, model.nv))
  for t in range(len(q)):
    data.qpos[:] = 0.0
    data.qpos[robot.root_qpos_adr + 3] = 1.0
    data.qpos[robot.joint_qpos_adr] = q[t]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    for leg, geom in enumerate(robot.foot_geom_ids):
      np.testing.assert_allclose(feet[t, leg], data.geom_xpos[geom], atol=1e-6)
      mujoco.mj_jac(model, data, jacp, None, data.geom_xpos[geom], model.geom_bodyid[geom])
      dofs = robot.joint_qvel_adr[3 * leg : 3 * leg + 3]
      np.testing.assert_allclose(jac[t, leg], jacp[:, dofs], atol=1e-5)


def test_ik_recovers_joint_angles_from_our_fk(retargeter):
  q_true = smooth_joint_trajectory(240, seed=1)
  targets = trunk_feet(retargeter, q_true)
  q = retargeter.solve(targets)
  err_mm = np.linalg.norm(trunk_feet(retargeter, q) - targets, axis=-1) * 1e3
  assert err_mm.max() < 1.0, err_mm.max()  # measured: 0.05 mm
  assert np.abs(q - q_true).max() < 0.01, np.abs(q - q_true).max()  # measured: ~3e-4 rad


def test_floor_keeps_unreachable_feet_above_ground(retargeter):
  # Trunk level at 0.3235 m; FR target 0.6 m below its hip (legs reach 0.45 m) and 0.1 m ahead.
  home = trunk_feet(retargeter, retargeter.legs.home_q[None])
  targets = home.copy()
  targets[0, 0] += [0.1, 0.0, -0.3]
  up, lift = np.array([[0.0, 0.0, 1.0]]), np.array([0.3235 - retargeter.legs.foot_radius])
  free = trunk_feet(retargeter, retargeter.solve(targets))
  floored = trunk_feet(retargeter, retargeter.solve(targets, up=up, lift=lift))
  clearance = lambda feet: feet[0, 0, 2] + lift[0]  # noqa: E731  (foot-sphere height above the floor)
  assert clearance(free) < -0.05  # pulled through the floor without the floor cost
  # On the floor with it: the residual is the 0.3 m pull over (1 + the floor weight 1000), 0.3 mm.
  assert -0.0005 < clearance(floored) < 0.001


def test_joint_bounds_hold(retargeter):
  # FR foot asked 0.25 m inwards (under the left leg): needs more hip adduction than its 0.697 rad.
  targets = trunk_feet(retargeter, retargeter.legs.home_q[None])
  targets[0, 0, 1] += 0.25
  q = retargeter.solve(targets)
  lo, hi = retargeter.legs.lower, retargeter.legs.upper
  assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
  assert hi[0] - 0.02 < q[0, 0] <= hi[0]  # the hip is pressed into its 0.02 rad soft-limit margin
  assert np.all(q[0, 2::3] <= -0.05 + 1e-6)  # knees stay on the home branch


# ------------------------------------------------------------------------------------------- targets


def test_pin_and_blend_hand_computed():
  # One foot (FR): stance 0-2 at x = 0, 0.01, 0.02 -> pinned at the mean 0.01; swing 3-5; stance 6-8 at
  # x = 0.5, 0.5, 0.5 -> pin 0.5 (no correction). Swing frames u = 1/4, 2/4, 3/4, smoothstep s = 0.156,
  # 0.5, 0.844 of the two ends' corrections (+0.01 - 0.02 = -0.01 at frame 2, 0 at frame 6).
  raw = np.zeros((9, 4, 3))
  raw[:, :, 2] = 0.04
  raw[:3, 0, 0] = [0.0, 0.01, 0.02]
  raw[3:6, 0, 0] = [0.2, 0.3, 0.4]
  raw[6:, 0, 0] = 0.5
  contact = np.ones((9, 4), bool)
  contact[3:6, 0] = False
  out = rt._pin_and_blend(raw, contact, foot_radius=0.025)  # noqa: SLF001
  np.testing.assert_allclose(out[:3, 0, 0], 0.01)
  np.testing.assert_allclose(out[6:, 0, 0], 0.5)
  s = np.array([0.15625, 0.5, 0.84375])
  np.testing.assert_allclose(out[3:6, 0, 0], raw[3:6, 0, 0] - 0.01 * (1 - s))
  np.testing.assert_allclose(out[contact][:, 2], 0.025)  # stance feet on the floor
  # Swing z: raw 0.04 with the ends' -0.015 corrections faded over 3 frames: never below the floor.
  assert np.all(out[3:6, 0, 2] >= 0.025) and np.all(out[3:6, 0, 2] <= 0.04)


def test_ballistic_refit_hand_computed():
  # Contact on frames 0-1 and 8-9, flight 2-7: the root is refitted through frames 1 and 8 with g.
  root = np.zeros((10, 3))
  root[:, 0] = np.arange(10) * 0.05
  root[:, 2] = 0.3
  contact = np.zeros((10, 4), bool)
  contact[[0, 1, 8, 9]] = True
  out, flight = rt._ballistic_root(root, contact, 60.0, rt.RetargetConfig())  # noqa: SLF001
  np.testing.assert_array_equal(flight, [0, 0, 1, 1, 1, 1, 1, 1, 0, 0])
  np.testing.assert_allclose(np.diff(out[1:9, 2], 2) * 3600, -9.81, atol=1e-9)
  # z = 0.3 + g/2 tau (D - tau) with D = 7/60 s; highest frames tau = 3/60, 4/60: 0.3 + 4.905 * 12 / 3600.
  np.testing.assert_allclose(out[:, 2].max(), 0.3 + 4.905 * 12 / 3600, atol=1e-12)
  np.testing.assert_allclose(out[:, 0], root[:, 0])  # horizontal motion already uniform


def test_report_hand_computed(retargeter):
  legs = retargeter.legs
  num = 61
  targets = np.zeros((num, 4, 3))
  targets[..., 0] = np.arange(4) * 0.2
  targets[..., 2] = legs.foot_radius
  feet = targets.copy()
  feet[:, 1, 0] += 0.002  # FL 2 mm off its target all the time
  feet[:, 2, 0] += 0.001 * np.arange(num)  # HR slides 1 mm per frame = 60 mm/s while planted
  feet[30, 3, 2] = legs.foot_radius - 0.003  # HL 3 mm into the floor once
  root = np.zeros((num, 3))
  root[:, 2] = 0.3
  scaling = rt.Scaling(1.0, 1.0, 0.0, 0.0, np.zeros((4, 3)))
  ft = rt.FootTargets(root, np.tile(np.eye(3), (num, 1, 1)), np.tile([1.0, 0, 0, 0], (num, 1)), targets,
                      targets, np.ones((num, 4), bool), np.zeros(num, bool), 0.0, scaling)  # fmt: skip
  q = np.tile(legs.home_q, (num, 1))
  q[5, 2] = 3.0  # one knee beyond its 2.45 rad limit
  report = rt.compute_report(feet, q, ft, legs, 60.0, 0.5)
  # Foot error: FL 2 mm always, HR k mm at frame k (mean 30 mm), HL 3 mm once: (2 + 30 + 3/61) / 4.
  np.testing.assert_allclose(report["foot_error_mm_mean"], (2 + 30 + 3 / 61) / 4, rtol=1e-6)
  np.testing.assert_allclose(report["foot_error_mm_max"], 60.0, rtol=1e-6)
  # Skating: HR 60 mm/s, the others 0 -> mean over all planted foot-steps 15 mm/s (HL's dip is vertical).
  np.testing.assert_allclose(report["skate_mm_per_s"], 15.0, rtol=1e-6)
  np.testing.assert_allclose(report["penetration_mm"], 3.0, rtol=1e-6)
  assert report["joint_limit_violations"] == 1
  # Robot contacts: HR moves 60 mm/s < 1 m/s and all feet are low, so all agree with the source.
  assert report["footfall_agreement"] == 1.0 and report["frames"] == num and report["solve_s"] == 0.5


# ------------------------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def synthetic_results(retargeter):
  sources = syn.generate_library(seed=0)
  scaling = rt.estimate_scaling(sources, retargeter.legs, retargeter.config)
  wanted = ("jump_running", "jump_standing", "jump_long", "jump_circle", "sprint_turns", "walk_square", "sit")
  results = {kp.name: rt.retarget_clip(retargeter, kp, scaling=scaling) for kp in sources if kp.name in wanted}
  return scaling, results


def test_scaling_of_the_synthetic_dog(synthetic_results, retargeter):
  scaling, _ = synthetic_results
  # Robot hip height 0.3235 m / dog leg-root height 1.05 * 0.386 = 0.4053 m -> 0.798.
  np.testing.assert_allclose(scaling.leg_ratio, 0.3235 / 0.4053, rtol=0.01)
  # Robot hip span 0.39 m / dog leg-root span 1.05 * 0.44 = 0.462 m.
  np.testing.assert_allclose(scaling.body_length_ratio, 0.39 / 0.462, rtol=1e-3)


def test_synthetic_jumps_and_sprint_on_the_robot(synthetic_results):
  _, results = synthetic_results
  for name, count in {"jump_running": 6, "jump_standing": 6, "jump_long": 5, "jump_circle": 5}.items():
    res = results[name]
    z = res.clip.root_pos[:, 2]
    apexes = labels.detect_jump_apexes(res.clip)
    assert len(apexes) == count, (name, z[apexes])
    assert np.all((z[apexes] > 0.5) & (z[apexes] < 0.6)), (name, z[apexes])  # issue: apex ~0.5-0.6 m
    flight = res.targets.flight
    inner = flight[1:-1] & flight[:-2] & flight[2:]
    assert inner.sum() >= count * 20, name  # ~0.4 s flights
    np.testing.assert_allclose(np.diff(z, 2)[inner] * 3600, -9.81, atol=1e-6)  # ballistic with true g
  speed, _ = labels.compute_root_speed(results["sprint_turns"].clip)
  assert 3.7 < speed.max() < 4.4, speed.max()  # "peaking near 4 m/s"
  for name, res in results.items():
    r = res.report
    assert r["foot_error_mm_mean"] < 1.0 and r["joint_limit_violations"] == 0, (name, r)
    assert r["skate_mm_per_s"] < 1.0 and r["penetration_mm"] < 0.1 and r["footfall_agreement"] > 0.98, (name, r)
    assert r["knee_penetration_mm"] == 0.0, (name, r)
    np.testing.assert_array_equal(res.clip.gait, syn.generate_clip(name).gait)  # generator's labels


def lowest_box_corners(robot, clip) -> dict[str, np.ndarray]:
  """Per box geom (trunk, thighs, calves) its lowest corner height over the clip's frames [T], m (MuJoCo C)."""
  model, data = robot.model, mujoco.MjData(robot.model)
  boxes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
  signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
  out = {model.geom(g).name: np.empty(clip.num_frames) for g in boxes}
  for t in range(clip.num_frames):
    data.qpos[robot.root_qpos_adr : robot.root_qpos_adr + 3] = clip.root_pos[t]
    data.qpos[robot.root_qpos_adr + 3 : robot.root_qpos_adr + 7] = clip.root_quat[t]
    data.qpos[robot.joint_qpos_adr] = clip.joint_pos[t]
    mujoco.mj_kinematics(model, data)
    for g in boxes:
      corners = data.geom_xpos[g] + (signs * model.geom_size[g]) @ data.geom_xmat[g].reshape(3, 3).T
      out[model.geom(g).name][t] = corners[:, 2].min()
  return out


def test_synthetic_sit_on_the_robot(synthetic_results, retargeter, robot):
  """The sit is deep (the paper's stage 2 asks for 0.1 m) and physically possible for this robot.

  The robot's knees bend backwards, so a hip can only come down to ~0.14 m with its foot under it (knee on
  the floor, calf flat); lower hips need the foot behind the hip and the knee up. The sit therefore has
  the hind hips at ~0.06 m, hind knees folded to ~-2.3 rad with the paws behind the hips, the trunk pitched
  nose-up ~33 deg and the front legs reaching forward (knee ~-1.1 rad, home -1.7; the dog's front leg
  scaled by the leg ratio is 0.40 m against the robot's 0.45 m, so it cannot be straighter).
  """
  clip = synthetic_results[1]["sit"].clip
  sitting = clip.gait == syn.GAIT_INDEX["sit"]
  z = clip.root_pos[:, 2]
  assert 0.15 < z[sitting].min() < 0.18, z[sitting].min()  # measured 0.162 m (was 0.229 m)
  held = sitting & (z < z[sitting].min() + 0.01)
  w, x, y, zq = clip.root_quat[held].T
  pitch = np.arcsin(2 * (x * zq - w * y))  # height of the trunk's x axis: nose up > 0
  assert np.all((pitch > 0.5) & (pitch < 0.7)), pitch  # measured 0.58 rad
  q = clip.joint_pos[held]
  assert np.all(q[:, [8, 11]] < -2.2) and np.all(q[:, [2, 5]] > -1.2), q.mean(0)  # hind folded, fronts extended
  lo, hi = retargeter.legs.lower, retargeter.legs.upper
  assert np.minimum(clip.joint_pos - lo, hi - clip.joint_pos).min() > 0.2  # measured 0.245 rad to a limit
  knees = ik.knee_heights(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
  assert knees[sitting].min() > 0.05, knees[sitting].min()  # measured 0.063 m
  for name, low in lowest_box_corners(robot, clip).items():
    assert low.min() > 0.015, (name, low.min())  # no box in the floor: measured trunk 0.038, calves 0.019 m


@pytest.mark.data
def test_real_dog_clips(shared_data):
  """Real mocap: a trot cycle, a 4 m/s gallop, a walk-to-trot take and walk04 (lying until frame ~213).

  Thresholds: stance targets are pinned, so skating is what the IK fails to hold (< 5 mm/s; measured
  0.3-1.7 mm/s); targets are within the robot's reach, so the mean foot error is the solver's residual
  (< 2 mm; measured 0.03-0.07 mm); footfall agreement per foot and frame >= 0.9 (measured 0.96-0.99).
  Knees: a standing or walking robot holds its knee hinges 0.15-0.3 m above the floor; only the folded
  poses of a lying dog push them down (walk04 untrimmed: 199 mm into the floor). With the lying frames
  dropped no knee may go below the floor (bound 1 mm; measured 0 on every trimmed dog_mocap clip).
  """
  names = ("dog_trot", "dog_run01", "dog_walk03", "dog_walk04")
  files = [shared_data / "dog_mocap" / f"{n}_joint_pos.txt" for n in names]
  clips, report = rt.retarget_files(files)
  assert [c.name for c in clips] == ["dog_trot", "dog_run01", "dog_walk03", "dog_walk04_seg0"]
  # walk04: low until 213 (pelvis < 0.3 m for 3.5 s), dropped with 18 frames (0.3 s) of padding.
  assert report["dog_walk04_seg0"]["source_frames"] == [232, 548] and clips[-1].num_frames == 316
  assert report["dog_trot"]["source_frames"] == [0, 33]  # 0.55 s, no lying frames: whole
  source, mirrored = plot.find_source(clips[-1])  # the plots find the piece of the file again
  assert not mirrored and source.num_frames == 316 and clips[-1].source.endswith("dog_walk04_joint_pos.txt[232:548]")
  np.testing.assert_array_equal(source.positions, kp_lib.read_dog_mocap(files[-1]).positions[232:548])
  for name, r in report.items():
    assert r["foot_error_mm_mean"] < 2.0, (name, r)
    assert r["skate_mm_per_s"] < 5.0, (name, r)
    assert r["joint_limit_violations"] == 0, (name, r)
    assert r["footfall_agreement"] >= 0.9, (name, r)
    assert r["penetration_mm"] < 1.0, (name, r)
    assert r["knee_penetration_mm"] < 1.0, (name, r)
  assert 0.8 < report["dog_run01"]["scaling"]["leg_ratio"] < 0.9  # 0.3235 m / ~0.38 m
  assert report["dog_run01"]["root_speed_mps"][1] > 3.5  # the gallop stays fast on the robot
  _, whole = rt.retarget_files(files[-1:], drop_lying=False)
  assert whole["dog_walk04"]["source_frames"] == [0, 548]
  assert whole["dog_walk04"]["knee_penetration_mm"] > 100.0  # the lying robot's knees in the floor


def test_min_hip_height_raises_the_root(retargeter):
  # The synthetic sit lowers the hind hips to ~0.06 m; with a 0.2 m floor for the hips the root rises.
  kp = syn.generate_clip("sit")
  scaling = rt.estimate_scaling([kp], retargeter.legs, retargeter.config)
  plain = rt.compute_foot_targets(kp, retargeter.legs, scaling, retargeter.config)
  config = rt.RetargetConfig(min_hip_height=0.2)
  raised = rt.compute_foot_targets(kp, retargeter.legs, scaling, config)
  hips_z = lambda ft: ft.root_pos[:, 2:] + np.einsum("tij,kj->tki", ft.root_rot, retargeter.legs.hips)[..., 2]  # noqa: E731
  assert hips_z(plain).min() < 0.15 and hips_z(raised).min() > 0.2 - 1e-9
  np.testing.assert_allclose(raised.root_pos[:60], plain.root_pos[:60])  # standing frames untouched


def test_retarget_files_npz_and_report(tmp_path, retargeter):
  kp = syn.generate_clip("stand").trimmed(0, 120)
  path = tmp_path / "my_dog.npz"
  kp_lib.save_keypoint_npz(kp, path)
  clips, report = rt.retarget_files([path, path], robot=retargeter.robot)
  assert [c.name for c in clips] == ["stand", "stand_2"] and clips[0].num_frames == 120
  np.testing.assert_array_equal(clips[0].gait, 0)  # stand labels stored in the file
  for key in ("frames", "fps", "foot_error_mm_mean", "foot_error_mm_max", "joint_limit_violations",
              "skate_mm_per_s", "penetration_mm", "footfall_agreement", "solve_s", "root_height_m"):  # fmt: skip
    assert key in report["stand"]
  out = rt.write_report(report, tmp_path / "REPORT.json")
  assert json.loads(out.read_text())["stand"]["frames"] == 120
  with pytest.raises(ValueError, match="no input files"):
    rt.retarget_files([])
  # A dog with its pelvis 0.25 m above the floor for 2 s is lying throughout: npz input keeps it by default
  # (lying frames are dropped by default for dog_mocap files only), dropping leaves nothing: a clear error.
  low = dataclasses.replace(kp, positions=kp.positions - np.isin(kp.keypoint_names, ["pelvis"])[:, None] * [0, 0, 0.25])
  kp_lib.save_keypoint_npz(low, tmp_path / "lying.npz")
  clips, report = rt.retarget_files([tmp_path / "lying.npz"], robot=retargeter.robot)
  assert [c.name for c in clips] == ["stand"] and report["stand"]["source_frames"] == [0, 120]
  with pytest.raises(ValueError, match="lying.npz.* lying segment"):
    rt.retarget_files([tmp_path / "lying.npz"], robot=retargeter.robot, drop_lying=True)


def test_builtin_library_builds_fast_caches_and_plots(tmp_path, monkeypatch, robot):
  monkeypatch.setenv(builtin.CACHE_ENV, str(tmp_path / "cache"))
  start = time.perf_counter()
  clips = builtin.builtin_clips(robot=robot)
  build_s = time.perf_counter() - start
  assert build_s < 60.0, build_s  # issue: under a minute on 2 cores (measured 2-3 s after JAX start-up)
  assert len(clips) == 2 * len(syn.RECIPES) and clips[-1].name == "sit_mirror"
  minutes = labels.gait_minutes(clips)
  # Measured: stand 1.35, walk 2.30, run 1.76, jump 0.65, sit 0.43 minutes; 6.5 in all.
  assert all(m > 0.4 for m in minutes.values()) and 6.0 < sum(minutes.values()) < 7.0, minutes
  assert 0.6 < minutes["jump"] < 1.0, minutes
  start = time.perf_counter()
  again = builtin.builtin_clips(robot=robot)
  assert time.perf_counter() - start < build_s / 3 and [c.name for c in again] == [c.name for c in clips]
  assert builtin.builtin_report(robot=robot)["sprint_turns"]["joint_limit_violations"] == 0
  fig2 = plot.plot_gait_minutes(clips, tmp_path / "minutes.png")
  fig = plot.plot_clip(clips, "jump_standing_mirror", tmp_path / "clip.png", robot=robot)
  assert fig2.stat().st_size > 10_000 and fig.stat().st_size > 50_000
  with pytest.raises(ValueError, match="no clip 'nope'"):
    plot.plot_clip(clips, "nope", tmp_path / "x.png", robot=robot)
