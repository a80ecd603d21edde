"""Shard integrity: every shard's sha256 against the record, before its first use.

What is hashed: each shard file, whole (`DATA/<split>/<run_id>.parquet`). Its sha256 is
computed once, from the bytes the builder has just produced, and recorded twice: in a
sidecar `<run_id>.parquet.sha256` written just before the shard is renamed into place (so a
shard finished by a killed build still has its record), and in `manifest.json` when the
build ends (the sidecars are then removed; the manifest is the record).

When it is checked: every reader opens a dataset through `manifest.open_dataset`, which
hashes every shard and compares it with the manifest before the command reads a sample or
writes a file; `shards.open_shard` checks again before each use (the torch loader, in its
worker processes too). A digest is computed at most once per process for one file state:
the cache key is (path, size, mtime_ns), so a long training does not re-read its shards
each epoch, and a file rewritten meanwhile is hashed again. `--no-verify` skips the check
(and says so in the log and the run's config).

On a mismatch: one line naming the shard, both digests and the manifest; exit status 2.
`sapi-sumo dataset` on the same folder rebuilds such a shard (builder.py).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

from sapi_sumo.config import ConfigError
from sapi_sumo.io import atomic_write_text, sha256_of

log = logging.getLogger(__name__)

SIDECAR_SUFFIX = ".sha256"
# (resolved path, size, mtime_ns) -> sha256 of the file in that state
_DIGESTS: dict[tuple[str, int, int], str] = {}
_WARNED: set[str] = set()


def _key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return (str(path.resolve()), st.st_size, st.st_mtime_ns)


def file_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 of the file at `path`, read at most once per process for one file state."""
    key = _key(Path(path))
    digest = _DIGESTS.get(key)
    if digest is None:
        digest = _DIGESTS[key] = sha256_of(path)
    return digest


def known_digests() -> dict[tuple[str, int, int], str]:
    """The digests this process has computed (handed to DataLoader workers, see stream.py)."""
    return dict(_DIGESTS)


def remember_digests(digests: dict[tuple[str, int, int], str]) -> None:
    """Take digests another process computed for the same file states (`known_digests`)."""
    _DIGESTS.update(digests)


def bytes_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def check_sha256(path: Path, expected: str, record: Path) -> None:
    """The file at `path` has the sha256 `expected` that `record` (a manifest) holds;
    else a one-line ConfigError naming the file and both digests."""
    if not expected:
        if str(record) not in _WARNED:
            _WARNED.add(str(record))
            log.warning("%s: lists shards without sha256; their bytes are not checked", record)
        return
    actual = file_sha256(path)
    if actual != expected:
        raise ConfigError(
            f"{path}: sha256 {actual} differs from {expected} in {record} (the shard was "
            "changed or damaged after the build; run `sapi-sumo dataset` on this folder "
            "with the same profile to rebuild it)"
        )


def warn_unverified(root: Path) -> None:
    """Log, once per dataset and process, that `--no-verify` skips the hash check."""
    if str(root) not in _WARNED:
        _WARNED.add(str(root))
        log.warning(
            "%s: --no-verify: the shards' sha256 are not checked against the manifest", root
        )


# --------------------------------------------------------------------------------------------
# Sidecars: the builder's record of a shard written since the last manifest


def sidecar_path(shard: Path) -> Path:
    return shard.with_name(shard.name + SIDECAR_SUFFIX)


def write_sidecar(shard: Path, digest: str) -> None:
    """Record `digest` for `shard` (call before the shard's own rename: sha256sum format)."""
    atomic_write_text(sidecar_path(shard), f"{digest}  {shard.name}\n")


def read_sidecar(shard: Path) -> str:
    """The digest recorded in `shard`'s sidecar ("" when there is none or it is unreadable)."""
    try:
        text = sidecar_path(shard).read_text().split()
    except (OSError, UnicodeDecodeError):
        return ""
    digest = text[0] if text else ""
    return digest if len(digest) == 64 and all(c in "0123456789abcdef" for c in digest) else ""


__all__ = [
    "SIDECAR_SUFFIX",
    "bytes_sha256",
    "check_sha256",
    "file_sha256",
    "known_digests",
    "read_sidecar",
    "remember_digests",
    "sidecar_path",
    "warn_unverified",
    "write_sidecar",
]
