"""Candidate results on disk, keyed by the knees' content hashes, the candidate, and the
code that computed them (so that a changed engine or protocol never serves old numbers)."""

from __future__ import annotations

import hashlib
import json
import os
from functools import cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
DEFAULT_DIR = Path(os.path.expanduser("~")) / ".cache" / "acldss" / "plans"


@cache
def code_digest() -> str:
    sources = sorted(p for part in ("knee", "protocols", "planning") for p in (PACKAGE / part).glob("*.py"))
    return hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]


class ResultCache:
    def __init__(self, directory: str | Path = DEFAULT_DIR):
        self.directory = Path(directory)

    def _path(self, key: str) -> Path:
        return self.directory / code_digest() / f"{key}.json"

    def get(self, key: str) -> dict | None:
        try:
            return json.loads(self._path(key).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def put(self, key: str, value: dict) -> None:
        path = self._path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f".{os.getpid()}.tmp")
        temporary.write_text(json.dumps(value))
        temporary.replace(path)  # whole or not at all
