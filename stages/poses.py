"""DVC stage `poses`: pycolmap SfM per scene, scored against ground-truth cameras where they exist."""

from dataclasses import asdict

from reconbench.atomic import write_json
from reconbench.poses import PosesConfig, run_poses
from reconbench.pipeline import stage

with stage("poses") as s:
    cfg = s.section(PosesConfig, "poses")
    s.tracker.log_params({"poses": asdict(cfg)})
    metrics = run_poses(cfg, s.root / "data" / "scenes", s.root / "data" / "poses")
    write_json(s.root / "reports" / "metrics" / "poses.json", metrics)
    for scene, m in metrics.get("scenes", {}).items():
        s.tracker.log_metrics({f"{scene}/{k}": v for k, v in m.items()})
    s.tracker.log_artifact(s.root / "reports" / "metrics" / "poses.json")
