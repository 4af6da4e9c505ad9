"""Content digests of files, the one home of `file_digest`.

Its callers store the digests (ingest's reuse manifest, training fingerprints in run.json), so each
keeps the algorithm, name mixing and length it was written with: changing one would invalidate what
they stored.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_CHUNK = 1 << 20


def file_digest(*paths: str | Path, algorithm: str = "sha256", names: bool = True,
                length: int | None = 16) -> str:
    """Hex digest over the contents of `paths` in order, read in 1 MiB chunks.

    algorithm: "sha256" or "blake2b" (16-byte digest). names: each file's name is hashed before its
    bytes, and a missing file hashes as `<missing>` (without names a missing file raises
    FileNotFoundError). length: hex characters kept (None: all).
    """
    h = hashlib.blake2b(digest_size=16) if algorithm == "blake2b" else hashlib.new(algorithm)
    for p in paths:
        p = Path(p)
        if names:
            h.update(p.name.encode())
            if not p.is_file():
                h.update(b"<missing>")
                continue
        with open(p, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
    digest = h.hexdigest()
    return digest if length is None else digest[:length]
