"""DVC stage `poses`: pycolmap SfM per scene, scored against ground-truth cameras where they exist."""

from dataclasses import asdict

from reconbench.atomic import write_json
from reconbench.pipeline import InputError, stage
from reconbench.poses import PosesConfig, PosesStageError, check_registration, run_poses, write_pose_views

with stage("poses") as s:
    cfg = s.section(PosesConfig, "poses")
    s.tracker.log_params({"poses": asdict(cfg)})
    metrics = run_poses(cfg, s.root / "data" / "scenes", s.root / "data" / "poses")
    write_pose_views(s.root / "data" / "scenes", s.root / "data" / "poses")
    metrics_file = s.root / "reports" / "metrics" / "poses.json"
    write_json(metrics_file, metrics)  # written even when the check below fails, so the reasons are visible
    for scene, m in metrics.get("scenes", {}).items():
        s.tracker.log_metrics({f"{scene}/{k}": v for k, v in m.items()})
    s.tracker.log_artifact(metrics_file)
    try:
        check_registration(metrics, cfg)
    except PosesStageError as e:
        raise InputError(str(e)) from e
