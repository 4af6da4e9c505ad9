"""The ingest stage library: every configured source becomes a canonical scene under data/scenes.

Entry points: `run_ingest(cfg, scenes_root, seed)`, `detect_format(path)`, the config dataclasses
`IngestConfig` / `SourceConfig`, and the reader registry `READERS` (kind -> "module:function").
"""

from reconbench.ingest.common import IngestContext, IngestError
from reconbench.ingest.config import IngestConfig, SourceConfig
from reconbench.ingest.detect import detect_format
from reconbench.ingest.registry import PROCEDURAL_KINDS, READERS, get_reader
from reconbench.ingest.run import run_ingest

__all__ = ["IngestConfig", "IngestContext", "IngestError", "PROCEDURAL_KINDS", "READERS", "SourceConfig",
           "detect_format", "get_reader", "run_ingest"]
