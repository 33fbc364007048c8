"""Keypoint clips and readers: dog_mocap parsing and axis conversion, our .npz format, clear errors for bad
files, body frames and toe contact detection on hand-made trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from vqloco.motion import keypoints as kp_lib

REQUIRED = kp_lib.REQUIRED_KEYPOINTS


def make_clip(positions: np.ndarray, name: str = "toy", fps: float = 60.0) -> kp_lib.KeypointClip:
  return kp_lib.KeypointClip(name, f"test:{name}", fps, positions, REQUIRED)


def standing_positions(num: int, yaw: float = 0.0) -> np.ndarray:
  """[num, 10, 3] a dog standing still: leg roots at (+-0.22, +-0.045, 0.4), toes below them."""
  roots = np.array([[0.22, -0.045, 0.4], [0.22, 0.045, 0.4], [-0.22, -0.045, 0.4], [-0.22, 0.045, 0.4]])
  toes = roots * [1.0, 1.0, 0.0]
  pts = np.concatenate([[[-0.16, 0.0, 0.47], [0.25, 0.0, 0.43]], roots, toes])
  c, s = np.cos(yaw), np.sin(yaw)
  pts = pts @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
  return np.repeat(pts[None], num, axis=0)


def write_rows(path, rows: np.ndarray) -> None:
  path.write_text("\n".join(",\t".join(f"{v:.5f}" for v in row) for row in rows) + "\n")


# ------------------------------------------------------------------------------------------- formats


def test_y_up_to_z_up_hand_computed():
  # +90 deg about x: (x, y, z) -> (x, -z, y); Y-up height 2 becomes Z-up height 2.
  np.testing.assert_allclose(kp_lib.y_up_to_z_up(np.array([1.0, 2.0, 3.0])), [1.0, -3.0, 2.0])


def test_dog_mocap_reader_roundtrip(tmp_path):
  rng = np.random.default_rng(0)
  raw = rng.normal(size=(5, 81))
  path = tmp_path / "dog_toy_joint_pos.txt"
  write_rows(path, raw)
  clip = kp_lib.read_dog_mocap(path)
  assert clip.name == "dog_toy" and clip.fps == 60.0 and clip.positions.shape == (5, 27, 3)
  expected = raw.round(5).reshape(5, 27, 3)
  np.testing.assert_allclose(clip.positions[..., 0], expected[..., 0])
  np.testing.assert_allclose(clip.positions[..., 1], -expected[..., 2])  # y = -z_file
  np.testing.assert_allclose(clip.positions[..., 2], expected[..., 1])  # z = y_file (up)
  np.testing.assert_allclose(clip.keypoint("FL_toe"), clip.positions[:, 10])  # data README: left-front toe = 10


@pytest.mark.data
def test_real_dog_mocap_file(shared_data):
  path = shared_data / "dog_mocap" / "dog_trot_joint_pos.txt"
  clip = kp_lib.read_dog_mocap(path)
  assert clip.num_frames == 33 and clip.positions.shape == (33, 27, 3)
  # First row of the file: pelvis (0, 0.45177, 0) in Y-up -> z = 0.45177 m (README: 0.45-0.48 m).
  np.testing.assert_allclose(clip.keypoint("pelvis")[0], [0.0, 0.0, 0.45177], atol=1e-6)
  # Toes are the lowest keypoints and close to the floor.
  assert np.all(clip.keypoints(kp_lib.TOE_KEYPOINTS)[..., 2].min(axis=0) < 0.03)


@pytest.mark.parametrize(
    "rows, message",
    [
        (np.zeros((4, 78)), "expected 81 columns"),  # one keypoint missing
        (np.zeros((0, 81)), "0 frame"),  # zero-length clip
        (np.zeros((1, 81)), "1 frame"),
    ],
)
def test_dog_mocap_bad_files_name_the_file(tmp_path, rows, message):
  path = tmp_path / "bad_joint_pos.txt"
  write_rows(path, rows) if len(rows) else path.write_text("")
  with pytest.raises(ValueError, match=message) as err:
    kp_lib.read_dog_mocap(path)
  assert str(path) in str(err.value)


def test_dog_mocap_nan_and_ragged_rows(tmp_path):
  rows = np.zeros((4, 81))
  rows[2, 5] = np.nan
  path = tmp_path / "nan_joint_pos.txt"
  write_rows(path, rows)
  with pytest.raises(ValueError, match=r"non-finite.*first \[2\]") as err:
    kp_lib.read_dog_mocap(path)
  assert str(path) in str(err.value)
  ragged = tmp_path / "ragged_joint_pos.txt"
  ragged.write_text("1,2,3\n1,2\n")
  with pytest.raises(ValueError, match="different column counts") as err:
    kp_lib.read_dog_mocap(ragged)
  assert str(ragged) in str(err.value)
  with pytest.raises(FileNotFoundError, match="missing_joint_pos.txt"):
    kp_lib.read_dog_mocap(tmp_path / "missing_joint_pos.txt")


def test_npz_roundtrip_and_y_up(tmp_path):
  clip = make_clip(standing_positions(6))
  clip = kp_lib.KeypointClip(clip.name, clip.source, 30.0, clip.positions, REQUIRED, gait=np.ones(6, int), loop=True)
  path = tmp_path / "toy.npz"
  kp_lib.save_keypoint_npz(clip, path)
  back = kp_lib.read_keypoints(path)
  assert back.name == "toy" and back.fps == 30.0 and back.loop and back.keypoint_names == REQUIRED
  np.testing.assert_allclose(back.positions, clip.positions, atol=1e-6)
  np.testing.assert_array_equal(back.gait, np.ones(6))
  # A Y-up file is rotated into Z up: a point stored at Y-up height 0.4 ends at z = 0.4.
  y_up = np.stack([clip.positions[..., 0], clip.positions[..., 2], -clip.positions[..., 1]], -1)
  np.savez(tmp_path / "yup.npz", positions=y_up, keypoint_names=np.array(REQUIRED), fps=60.0, up_axis="y")
  np.testing.assert_allclose(kp_lib.load_keypoint_npz(tmp_path / "yup.npz").positions, clip.positions, atol=1e-12)


def test_npz_bad_files_name_the_file(tmp_path):
  pos = standing_positions(4)
  missing = tmp_path / "missing_toe.npz"
  np.savez(missing, positions=pos[:, :-1], keypoint_names=np.array(REQUIRED[:-1]), fps=60.0)
  with pytest.raises(ValueError, match=r"required keypoint\(s\) \['HL_toe'\] missing") as err:
    kp_lib.load_keypoint_npz(missing)
  assert str(missing) in str(err.value)
  no_fps = tmp_path / "no_fps.npz"
  np.savez(no_fps, positions=pos, keypoint_names=np.array(REQUIRED))
  with pytest.raises(ValueError, match=r"no_fps.npz: missing key 'fps'"):
    kp_lib.load_keypoint_npz(no_fps)
  empty = tmp_path / "empty.npz"
  np.savez(empty, positions=np.zeros((0, 10, 3)), keypoint_names=np.array(REQUIRED), fps=60.0)
  with pytest.raises(ValueError, match=r"empty.npz: clip has 0 frame"):
    kp_lib.load_keypoint_npz(empty)
  with pytest.raises(ValueError, match="cannot tell the keypoint format"):
    kp_lib.read_keypoints(tmp_path / "clip.bvh")


# ------------------------------------------------------------------------------------------- analysis


def test_body_frames_follow_heading():
  # The standing dog turned by 90 deg faces +y: forward (0, 1, 0), left (-1, 0, 0), up (0, 0, 1).
  clip = make_clip(standing_positions(3, yaw=np.pi / 2))
  centre, rot = kp_lib.compute_body_frames(clip, neck_weight=0.0)
  np.testing.assert_allclose(centre, [[0.0, 0.0, 0.4]] * 3, atol=1e-12)
  np.testing.assert_allclose(rot[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_toe_contacts_by_height_and_speed():
  # FR toe: planted for 10 frames, lifted 5 cm for 10, planted again; at 60 fps the lift edges move
  # 0.05 m per frame vertically but not horizontally, so height alone decides: contact = not lifted.
  pos = standing_positions(30)
  pos[10:20, REQUIRED.index("FR_toe"), 2] += 0.05
  # FL toe slides horizontally at 3 m/s (0.05 m/frame) while touching the floor: not a contact.
  pos[:, REQUIRED.index("FL_toe"), 0] += 0.05 * np.arange(30)
  contact = kp_lib.detect_toe_contacts(make_clip(pos))
  np.testing.assert_array_equal(contact[:, 0], np.r_[np.ones(10), np.zeros(10), np.ones(10)].astype(bool))
  assert not contact[:, 1].any() and contact[:, 2:].all()
  np.testing.assert_allclose(kp_lib.toe_resting_heights(make_clip(pos)), 0.0, atol=1e-12)


def test_debounce_and_runs():
  flags = np.array([1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0], bool)
  # Gaps first: the interior 1-frame gap at index 2 is filled, the trailing one at index 10 is an end
  # run and kept. Then runs: the interior 1-frame run at index 9 is dropped.
  np.testing.assert_array_equal(kp_lib.debounce(flags, 2), [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0])
  assert kp_lib.find_runs(flags, True) == [(0, 2), (3, 6), (9, 10)]


# ------------------------------------------------------------------------------------------- lying frames


def test_lying_segments_hand_computed():
  # 560 frames at 60 fps, pelvis 0.47 m, toes on the floor. Low (pelvis 0.1 m < 0.3 m):
  #   [100, 200): 1.67 s > 1 s -> lying, padded by 0.3 s = 18 frames: [82, 218);
  #   [300, 330): 0.5 s -> a dip, kept;
  #   [400, 440) and [460, 500): 0.67 s each, 20 frames (0.33 s < 0.6 s) apart -> joined into [400, 500),
  #   1.67 s -> lying [382, 518).
  # Kept: [0, 82) (1.37 s), [218, 382) (2.7 s); [518, 560) is 0.7 s < min_segment 1 s -> dropped.
  pos = standing_positions(560)
  pelvis = REQUIRED.index("pelvis")
  pos[:, pelvis, 2] = 0.47
  for start, stop in [(100, 200), (300, 330), (400, 440), (460, 500)]:
    pos[start:stop, pelvis, 2] = 0.1
  clip = make_clip(pos)
  lying = kp_lib.lying_frames(clip)
  np.testing.assert_array_equal(np.flatnonzero(np.diff(lying.astype(int))) + 1, [82, 218, 382, 518])
  assert kp_lib.non_lying_segments(clip) == [(0, 82), (218, 382)]
  pieces = kp_lib.split_lying(clip)
  assert [(p.name, frames) for p, frames in pieces] == [("toy_seg0", (0, 82)), ("toy_seg1", (218, 382))]
  np.testing.assert_array_equal(pieces[1][0].positions, pos[218:382])
  assert pieces[1][0].source == "test:toy[218:382]"  # errors still name the file; the range finds it again
  # A clip without lying frames comes back whole and keeps its name, however short.
  short = make_clip(standing_positions(30))
  assert [(p.name, f) for p, f in kp_lib.split_lying(short)] == [("toy", (0, 30))]
  # A stricter rule (2 s) finds no lying segment at all.
  assert kp_lib.non_lying_segments(clip, kp_lib.LyingConfig(min_duration=2.0)) == [(0, 560)]


@pytest.mark.data
def test_lying_segments_match_the_trim_points(shared_data):
  """The kept segments of the real clips against the trim points of dog_clips_info.txt (frames).

  Our segments start within 15 frames (0.25 s) of each listed trim start (measured: 0-13 frames) and keep
  every frame up to each listed trim end (ours end 4-41 frames later: the listed ends are cut early).
  """
  trims = {"walk00": (90, None), "walk01": (290, None), "walk02": (394, None), "walk04": (232, None),
           "run00": (397, None), "walk05": (200, 545), "run04": (487, 716), "walk06": (170, 392),
           "turn00": (326, 747), "run01": (0, None), "walk03": (0, None)}  # fmt: skip
  for name, (start, stop) in trims.items():
    clip = kp_lib.read_dog_mocap(shared_data / "dog_mocap" / f"dog_{name}_joint_pos.txt")
    segments = kp_lib.non_lying_segments(clip)
    assert len(segments) == 1, (name, segments)
    ours = segments[0]
    assert abs(ours[0] - start) <= 15, (name, ours)
    assert ours[1] >= (stop or clip.num_frames), (name, ours)


def test_read_keypoint_source_reads_pieces(tmp_path):
  clip = make_clip(standing_positions(10) + np.arange(10)[:, None, None] * [0.01, 0.0, 0.0])
  kp_lib.save_keypoint_npz(clip, tmp_path / "dog.npz")
  piece = kp_lib.read_keypoint_source(f"{tmp_path / 'dog.npz'}[2:5]")
  assert piece.num_frames == 3 and piece.source == f"{tmp_path / 'dog.npz'}[2:5]"
  np.testing.assert_allclose(piece.positions, clip.positions[2:5], atol=1e-6)  # float32 in the file
  assert kp_lib.read_keypoint_source(str(tmp_path / "dog.npz")).num_frames == 10
  with pytest.raises(FileNotFoundError, match="nope.npz"):
    kp_lib.read_keypoint_source(f"{tmp_path / 'nope.npz'}[2:5]")
