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
