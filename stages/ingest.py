"""DVC stage `ingest`: every source in params `ingest.sources` -> canonical scenes in data/scenes/."""

from dataclasses import asdict

from reconbench.ingest import IngestConfig, run_ingest
from reconbench.pipeline import stage

with stage("ingest") as s:
    cfg = s.section(IngestConfig, "ingest")
    s.tracker.log_params({"ingest": asdict(cfg)})
    names = run_ingest(cfg, s.root / "data" / "scenes", seed=s.seed, repo_root=s.root)
    s.tracker.log_metrics({"n_scenes": len(names)})
    print(f"[ingest] {len(names)} scenes: {', '.join(names)}")
