"""Motion data: quaternions and forward kinematics, clips and the flat-array motion library, reference
sampling, readers for external motion files and automatic gait labels."""

from vqloco.motion.kinematics import (
    ForwardKinematics,
    body_poses,
    foot_positions,
    foot_positions_in_trunk,
    gravity_in_body,
    heading_frame_to_world,
    heading_quat,
    make_forward_kinematics,
    matrix_to_quat,
    np_quat_from_yaw,
    np_quat_multiply,
    np_quat_to_rotvec,
    np_yaw_of_quat,
    quat_angle_between,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_rotvec,
    quat_from_yaw,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_rotate_inverse,
    quat_slerp,
    quat_standardize,
    quat_to_axis_angle,
    quat_to_matrix,
    quat_to_rotvec,
    remove_heading,
    vector_from_heading_frame,
    vector_to_heading_frame,
    world_to_heading_frame,
    yaw_of_quat,
)
from vqloco.motion.clip import (
    GAITS,
    MotionClip,
    MotionLibrary,
    compute_clip_velocities,
    compute_cycle_transform,
    load_clip,
    read_clips_file,
    save_clips,
)
from vqloco.motion.sampling import (
    ReferenceState,
    compute_frame_blend,
    motion_ended,
    sample_reference,
    sample_references_ahead,
)
from vqloco.motion.labels import (
    GaitLabelConfig,
    clip_stats,
    compute_gait_labels,
    compute_root_speed,
    detect_jump_apexes,
    find_height_peaks,
    gait_minutes,
    gait_names,
    label_clip,
    merge_short_segments,
)
from vqloco.motion.formats import load_clips, load_max_json, repair_joint_glitches

# --- keypoints & retargeting ---
# (vqloco.motion.plot is not imported here: it pulls in matplotlib.)
from vqloco.motion.keypoints import (
    DOG_MOCAP_KEYPOINTS,
    REQUIRED_KEYPOINTS,
    ContactConfig,
    KeypointClip,
    LyingConfig,
    compute_body_frames,
    detect_toe_contacts,
    load_keypoint_npz,
    lying_frames,
    non_lying_segments,
    read_dog_mocap,
    read_keypoint_source,
    read_keypoints,
    save_keypoint_npz,
    split_lying,
)
from vqloco.motion.ik import IKConfig, IKWeights, make_ik_solver
from vqloco.motion.retarget import (
    FootTargets,
    RetargetConfig,
    Retargeter,
    RetargetResult,
    Scaling,
    compute_foot_targets,
    compute_report,
    estimate_scaling,
    make_retargeter,
    retarget_clip,
    retarget_files,
    write_report,
)
from vqloco.motion.synthetic import RECIPES, DogSkeleton, SitPose, generate_clip, generate_library
from vqloco.motion.mirror import make_joint_mirror, mirror_clip, with_mirrors
from vqloco.motion.builtin import builtin_clips, builtin_library, builtin_report
