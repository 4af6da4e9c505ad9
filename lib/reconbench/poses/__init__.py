"""Camera poses by pycolmap SfM, scored against ground truth where it exists (the `poses` stage).

    from reconbench.poses import PosesConfig, run_poses, check_registration
    metrics = run_poses(PosesConfig(), "data/scenes", "data/poses")   # {"scenes": {name: {...}}}
    write_json("reports/metrics/poses.json", metrics)
    check_registration(metrics, cfg)      # PosesStageError if all failed (any, with failed_scene_policy fail)
"""

from reconbench.poses.config import PosesConfig, SiftConfig
from reconbench.poses.stage import PosesStageError, check_registration, failed_scenes, run_poses, write_pose_views

__all__ = ["PosesConfig", "SiftConfig", "PosesStageError", "check_registration", "failed_scenes", "run_poses",
           "write_pose_views"]
