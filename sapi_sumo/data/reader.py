"""Read a dataset folder: manifest, shards, and a streaming torch dataset of whole batches.

    info = open_dataset("data/tiny")                  # checks manifest and shard files
    loader = make_loader(info, "train", 64, shuffle=True, seed=0, workers=2)
    for epoch in range(epochs):
        loader.dataset.set_epoch(epoch)
        for batch in loader:  # {"raster": uint8 (B,12,2,H,W), "history": (B,12,2),
            ...               #  "future": (B,15,2), "index": int64 (B,)}

The unit of reading is one Parquet row group of one shard. Per epoch the (shard, row group)
units are shuffled with a generator seeded by (seed, epoch), dealt out round-robin to the
DataLoader workers, and each worker shuffles rows within a buffer of a few row groups. A row
group is decoded as whole arrays (np.frombuffer on the raster column's data buffer), never
sample by sample.

`index` is a sample's position in its split: shards in manifest order, rows in file order.
`read_split_table(info, split, columns)` returns rows in that same order, so
`table.take(batch["index"])` joins a batch to its metadata.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from sapi_sumo.config import ConfigError
from sapi_sumo.data.schema import FUTURE_STEPS, HISTORY_STEPS, schema_metadata
from sapi_sumo.io import sha256_of

ARRAY_COLUMNS = ("raster", "history_xy_m", "future_xy_m")
DEFAULT_BUFFER_GROUPS = 4


@dataclass(frozen=True)
class ShardInfo:
    """One shard of the manifest; `path` is absolute."""

    path: Path
    split: str
    run_id: str
    rows: int
    sha256: str
    bytes: int | None = None  # file size the manifest recorded (None in old manifests)


@dataclass(frozen=True)
class DatasetInfo:
    """An opened dataset folder (see schema.py for the files' contents)."""

    root: Path
    name: str
    raster_shape: tuple[int, int, int, int]  # (12, 2, H, W)
    metres_per_px: float
    shards: dict[str, tuple[ShardInfo, ...]]  # split -> shards in manifest order
    counts: dict[str, Any]
    manifest: dict[str, Any]

    @property
    def raster_hw(self) -> tuple[int, int]:
        return self.raster_shape[2], self.raster_shape[3]

    def split_rows(self, split: str) -> int:
        return sum(s.rows for s in self.split_shards(split))

    def split_shards(self, split: str) -> tuple[ShardInfo, ...]:
        if split not in self.shards:
            known = ", ".join(sorted(self.shards)) or "none"
            raise ConfigError(f"{self.root / 'manifest.json'}: no split {split!r} (has: {known})")
        return self.shards[split]

    def manifest_sha256(self) -> str:
        return hashlib.sha256((self.root / "manifest.json").read_bytes()).hexdigest()

    def describe(self) -> dict:
        """What run folders and reports record about the dataset they used."""
        return {
            "name": self.name,
            "path": str(self.root.resolve()),
            "manifest_sha256": self.manifest_sha256(),
            "raster_shape": list(self.raster_shape),
            "metres_per_px": self.metres_per_px,
        }


def open_dataset(path: str | Path, *, verify_hashes: bool = False) -> DatasetInfo:
    """Read `path/manifest.json` and check that every listed shard exists.

    Args:
        path: dataset folder.
        verify_hashes: also compare every shard's sha256 with the manifest (reads all bytes).

    Raises:
        ConfigError: missing folder or manifest, malformed JSON or fields, missing shard,
            hash mismatch; the one-line message names the file.
    """
    root = Path(path)
    manifest_path = root / "manifest.json"
    if not root.is_dir():
        raise ConfigError(f"{root}: dataset folder not found")
    if not manifest_path.is_file():
        raise ConfigError(f"{manifest_path}: manifest not found (is {root} a dataset folder?)")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{manifest_path}: malformed JSON ({exc})") from None
    if not isinstance(manifest, dict):
        raise ConfigError(f"{manifest_path}: malformed manifest (not a JSON object)")
    try:
        shape = tuple(int(v) for v in manifest["raster_shape"])
        if len(shape) != 4 or shape[:2] != (HISTORY_STEPS, 2) or min(shape) < 1:
            raise ValueError(f"raster_shape {list(shape)} is not [12, 2, H, W]")
        shards: dict[str, list[ShardInfo]] = {}
        for entry in manifest["shards"]:
            shard = ShardInfo(
                path=root / entry["path"],
                split=str(entry["split"]),
                run_id=str(entry.get("run_id", "")),
                rows=int(entry["rows"]),
                sha256=str(entry.get("sha256", "")),
                bytes=int(entry["bytes"]) if "bytes" in entry else None,
            )
            shards.setdefault(shard.split, []).append(shard)
        info = DatasetInfo(
            root=root,
            name=str(manifest.get("name", root.name)),
            raster_shape=shape,  # type: ignore[arg-type]
            metres_per_px=float(manifest.get("metres_per_px", math.nan)),
            shards={k: tuple(v) for k, v in shards.items()},
            counts=dict(manifest.get("counts", {})),
            manifest=manifest,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(
            f"{manifest_path}: malformed manifest ({type(exc).__name__}: {exc})"
        ) from None
    for split_shards in info.shards.values():
        for shard in split_shards:
            check_shard_file(shard, manifest_path, verify_hash=verify_hashes)
    return info


def check_shard_file(shard: ShardInfo, manifest_path: Path, *, verify_hash: bool = False) -> None:
    """The shard exists with the size the manifest recorded (and, on demand, its sha256).

    The size check is cheap and runs whenever a dataset is opened; the hash reads every byte
    (`sapi-sumo verify`).
    """
    if not shard.path.is_file():
        raise ConfigError(f"{shard.path}: shard listed in {manifest_path} is missing")
    size = shard.path.stat().st_size
    if shard.bytes is not None and size != shard.bytes:
        raise ConfigError(
            f"{shard.path}: {size} bytes, {manifest_path} says {shard.bytes} (the shard was "
            "changed or truncated; rebuild the dataset)"
        )
    if verify_hash and shard.sha256 and sha256_of(shard.path) != shard.sha256:
        raise ConfigError(
            f"{shard.path}: sha256 differs from {manifest_path} (the shard was changed; rebuild "
            "the dataset)"
        )


# --------------------------------------------------------------------------------------------
# Shard access


def _corrupt(path: Path, exc: BaseException) -> ConfigError:
    reason = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
    return ConfigError(f"{path}: corrupt or truncated shard ({reason})")


def _open_shard(info: DatasetInfo, shard: ShardInfo) -> pq.ParquetFile:
    """Open a shard and check its schema metadata and row count against the manifest."""
    try:
        pf = pq.ParquetFile(shard.path)
        schema = pf.schema_arrow
    except (pa.ArrowException, OSError) as exc:
        raise _corrupt(shard.path, exc) from None
    try:
        meta = schema_metadata(schema, str(shard.path))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if tuple(meta.get("raster_shape", ())) != info.raster_shape:
        raise ConfigError(
            f"{shard.path}: raster shape {meta.get('raster_shape')} differs from the manifest's "
            f"{list(info.raster_shape)}"
        )
    missing = [c for c in ARRAY_COLUMNS if c not in schema.names]
    if missing:
        raise ConfigError(f"{shard.path}: missing columns {missing}")
    if pf.metadata.num_rows != shard.rows:
        raise ConfigError(
            f"{shard.path}: {pf.metadata.num_rows} rows, the manifest says {shard.rows}"
        )
    return pf


def _decode(table: pa.Table, raster_shape: Sequence[int], source: Path) -> dict[str, np.ndarray]:
    """Arrays of one row group: raster uint8 (N,12,2,H,W), history (N,12,2), future (N,15,2)."""
    n = table.num_rows
    raster_col = table.column("raster").combine_chunks()
    if raster_col.null_count:
        raise ConfigError(f"{source}: null rasters")
    nbytes = int(np.prod(raster_shape))
    data = raster_col.buffers()[1]  # fixed-size binary: [validity, data]
    raster = np.frombuffer(
        data, dtype=np.uint8, count=n * nbytes, offset=raster_col.offset * nbytes
    )
    out = {"raster": raster.reshape(n, *raster_shape)}
    for column, key, steps in (
        ("history_xy_m", "history", HISTORY_STEPS),
        ("future_xy_m", "future", FUTURE_STEPS),
    ):
        values = table.column(column).combine_chunks().flatten()  # honours the array offset
        out[key] = values.to_numpy(zero_copy_only=False).astype(np.float32, copy=False)
        out[key] = out[key].reshape(n, steps, 2)
    return out


def _read_group(
    pf: pq.ParquetFile, group: int, info: DatasetInfo, path: Path
) -> dict[str, np.ndarray]:
    try:
        table = pf.read_row_group(group, columns=list(ARRAY_COLUMNS))
        return _decode(table, info.raster_shape, path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise _corrupt(path, exc) from None


def _gather(groups: list[dict[str, np.ndarray]], rows: np.ndarray) -> dict[str, np.ndarray]:
    """Rows `rows` (positions in the groups laid end to end) copied once into new arrays.

    Gathering straight from each group avoids concatenating the whole buffer first, which
    would copy every raster of the buffer once more per refill.
    """
    sizes = np.array([len(g["index"]) for g in groups])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    owner = np.searchsorted(starts, rows, side="right") - 1  # (len(rows),) group of each row
    local = rows - starts[owner]
    out = {}
    for key, first in groups[0].items():
        if len(groups) == 1:
            out[key] = first[local]
            continue
        out[key] = np.empty((len(rows), *first.shape[1:]), first.dtype)
        for g in np.unique(owner):
            mask = owner == g
            out[key][mask] = groups[g][key][local[mask]]
    return out


def _to_tensors(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {key: torch.from_numpy(value) for key, value in arrays.items()}


class ShardStream(IterableDataset):
    """Batches of one split, streamed row group by row group (see the module docstring).

    Deterministic given (seed, epoch, number of workers). Every sample of the split comes
    exactly once per epoch; with k workers each worker ends with its own partial batch
    (unless drop_last).
    """

    def __init__(
        self,
        info: DatasetInfo,
        split: str,
        batch_size: int,
        *,
        shuffle: bool,
        seed: int = 0,
        epoch: int = 0,
        workers: int = 0,
        buffer_groups: int = DEFAULT_BUFFER_GROUPS,
        drop_last: bool = False,
    ) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.info, self.split, self.batch_size = info, split, int(batch_size)
        self.shuffle, self.seed, self.epoch = shuffle, int(seed), int(epoch)
        self.workers, self.buffer_groups, self.drop_last = int(workers), buffer_groups, drop_last
        # (shard index, row group, first index of the group in the split, rows)
        self.units: list[tuple[int, int, int, int]] = []
        offset = 0
        for shard_index, shard in enumerate(info.split_shards(split)):
            pf = _open_shard(info, shard)
            for group in range(pf.metadata.num_row_groups):
                rows = pf.metadata.row_group(group).num_rows
                self.units.append((shard_index, group, offset, rows))
                offset += rows
        self.rows = offset

    def set_epoch(self, epoch: int) -> None:
        """Select the shuffle of `epoch` (call before iterating; workers see it at iter())."""
        self.epoch = int(epoch)

    def _worker_units(self, worker: int, num_workers: int) -> list[tuple[int, int, int, int]]:
        order = np.arange(len(self.units))
        if self.shuffle:
            order = np.random.default_rng([self.seed, self.epoch]).permutation(len(self.units))
        return [self.units[i] for i in order[worker::num_workers]]

    def num_batches(self, num_workers: int | None = None) -> int:
        """Batches per epoch with `num_workers` DataLoader workers (default: self.workers)."""
        k = max(1, self.workers if num_workers is None else num_workers)
        per_worker = [sum(u[3] for u in self._worker_units(w, k)) for w in range(k)]
        if self.drop_last:
            return sum(rows // self.batch_size for rows in per_worker)
        return sum(math.ceil(rows / self.batch_size) for rows in per_worker)

    def __len__(self) -> int:
        return self.num_batches()

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        worker_info = get_worker_info()
        worker, num_workers = (
            (0, 1) if worker_info is None else (worker_info.id, worker_info.num_workers)
        )
        units = self._worker_units(worker, num_workers)
        rng = np.random.default_rng([self.seed, self.epoch, worker, 1])
        shards = self.info.split_shards(self.split)
        files: dict[int, pq.ParquetFile] = {}
        pending: list[dict[str, np.ndarray]] = []
        for position, (shard_index, group, offset, rows) in enumerate(units):
            shard = shards[shard_index]
            if shard_index not in files:
                files[shard_index] = _open_shard(self.info, shard)
            arrays = _read_group(files[shard_index], group, self.info, shard.path)
            arrays["index"] = np.arange(offset, offset + rows, dtype=np.int64)
            pending.append(arrays)
            last = position == len(units) - 1
            if not last and self.shuffle and len(pending) < self.buffer_groups:
                continue
            pool_rows = sum(len(p["index"]) for p in pending)
            order = rng.permutation(pool_rows) if self.shuffle else np.arange(pool_rows)
            full = pool_rows // self.batch_size * self.batch_size
            for start in range(0, full, self.batch_size):
                yield _to_tensors(_gather(pending, order[start : start + self.batch_size]))
            rest = order[full:]
            if last:
                if len(rest) and not self.drop_last:
                    yield _to_tensors(_gather(pending, rest))
                pending = []
            else:  # keep the remainder (under one batch) for the next buffer
                pending = [_gather(pending, rest)] if len(rest) else []


def make_loader(
    dataset: DatasetInfo,
    split: str,
    batch_size: int,
    *,
    shuffle: bool,
    seed: int = 0,
    workers: int = 0,
    epoch: int = 0,
    drop_last: bool = False,
    pin_memory: bool = False,
) -> DataLoader:
    """A DataLoader over `ShardStream` that yields whole batches (batch_size=None).

    Call `loader.dataset.set_epoch(e)` before each epoch for a new shuffle.
    """
    stream = ShardStream(
        dataset,
        split,
        batch_size,
        shuffle=shuffle,
        seed=seed,
        epoch=epoch,
        workers=workers,
        drop_last=drop_last,
    )
    return DataLoader(
        stream,
        batch_size=None,
        num_workers=workers,
        pin_memory=pin_memory,
        persistent_workers=False,  # workers are re-created per epoch and so see set_epoch
    )


# --------------------------------------------------------------------------------------------
# Whole splits


def read_split_table(
    dataset: DatasetInfo, split: str, columns: Sequence[str] | None = None
) -> pa.Table:
    """The given columns of a whole split (shards in manifest order: row i has index i)."""
    tables = []
    for shard in dataset.split_shards(split):
        _open_shard(dataset, shard)
        try:
            tables.append(pq.read_table(shard.path, columns=list(columns) if columns else None))
        except (pa.ArrowException, OSError) as exc:
            raise _corrupt(shard.path, exc) from None
    if not tables:
        raise ConfigError(f"{dataset.root / 'manifest.json'}: split {split!r} has no shards")
    return pa.concat_tables(tables)


def read_split_arrays(dataset: DatasetInfo, split: str) -> dict[str, np.ndarray]:
    """A whole split in memory: raster (N,12,2,H,W) uint8, history, future, index (N,)."""
    parts = []
    offset = 0
    for shard in dataset.split_shards(split):
        pf = _open_shard(dataset, shard)
        for group in range(pf.metadata.num_row_groups):
            arrays = _read_group(pf, group, dataset, shard.path)
            rows = len(arrays["history"])
            arrays["index"] = np.arange(offset, offset + rows, dtype=np.int64)
            offset += rows
            parts.append(arrays)
    if not parts:
        raise ConfigError(f"{dataset.root / 'manifest.json'}: split {split!r} has no rows")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


__all__ = [
    "DatasetInfo",
    "ShardInfo",
    "ShardStream",
    "make_loader",
    "open_dataset",
    "read_split_arrays",
    "read_split_table",
]
