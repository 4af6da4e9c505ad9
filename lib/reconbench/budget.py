"""The default profile's time budget: minutes of pipeline time per stage group on this project's reference
machine (2 cores, no GPU), and which group a stage belongs to. `reconbench run --jobs N` orders its chains by
it, the report's "Where the time goes" section sets each group's measured time against it."""

from __future__ import annotations

SHARE_MINUTES = {"ingest+poses": 4, "reconstructions": 3, "volumetric": 9, "mvs": 12, "mono_depth": 8, "splat": 9}


def stage_group(stage: str) -> str:
    """'ingest' / 'poses' -> 'ingest+poses'; 'reconstruct@<scene>' -> 'reconstructions';
    '<step>@<family>' (dataset, train, evaluate) -> the family; anything else (report) -> itself.

    >>> stage_group("poses"), stage_group("reconstruct@fountain_p11"), stage_group("train@mvs"), stage_group("report")
    ('ingest+poses', 'reconstructions', 'mvs', 'report')
    """
    if stage in ("ingest", "poses"):
        return "ingest+poses"
    step, _, item = stage.partition("@")
    if step == "reconstruct":
        return "reconstructions"
    return item or stage
