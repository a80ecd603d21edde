"""Progress that behaves: a bar on a terminal, a few plain lines in a log.

When stderr is a terminal, `progress` is a tqdm bar. When it is not (`make demo > log`, CI,
Slurm), no bar is drawn: the loop logs one line when it starts (for long ones) and one when
it ends, with the count, the time and the rate, so a log holds a line per stage or epoch
instead of thousands of bar updates. `SAPI_SUMO_PROGRESS=bar|lines|off` overrides the choice.

    for batch in progress(loader, "validate", unit="batch"):
        ...
    with progress(total=len(tasks), desc="dataset", unit="run") as bar:
        bar.update(1); bar.set_postfix_str("run 3: 120 samples")
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any

log = logging.getLogger("sapi_sumo.progress")


def mode() -> str:
    """ "bar" on a terminal, "lines" otherwise; SAPI_SUMO_PROGRESS overrides."""
    chosen = os.environ.get("SAPI_SUMO_PROGRESS", "").strip().lower()
    if chosen in ("bar", "lines", "off"):
        return chosen
    return "bar" if sys.stderr.isatty() else "lines"


class _Lines:
    """The bar's interface without a bar: logs at the end (and every `every_s` seconds)."""

    def __init__(
        self,
        iterable: Iterable[Any] | None,
        desc: str,
        total: int | None,
        unit: str,
        quiet: bool,
        every_s: float = 60.0,
    ) -> None:
        self.iterable, self.desc, self.unit, self.quiet = iterable, desc, unit, quiet
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.n, self.postfix = total, 0, ""
        self.initial = 0
        self.every_s, self.started = every_s, time.perf_counter()
        self.last_report = self.started
        self.closed = False

    def __iter__(self) -> Iterator[Any]:
        assert self.iterable is not None
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> _Lines:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if not self.quiet and now - self.last_report >= self.every_s:
            self.last_report = now
            log.info("%s: %s", self.desc, self._status(now))

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.postfix = text

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def _status(self, now: float) -> str:
        seconds = now - self.started
        of = f"/{self.total}" if self.total is not None else ""
        done = self.n - self.initial
        rate = f", {done / seconds:.1f} {self.unit}/s" if seconds > 0 and done else ""
        extra = f" ({self.postfix})" if self.postfix else ""
        return f"{self.n}{of} {self.unit} in {seconds:.1f} s{rate}{extra}"

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if not self.quiet:
            log.info("%s: done, %s", self.desc, self._status(time.perf_counter()))


def progress(
    iterable: Iterable[Any] | None = None,
    desc: str = "",
    *,
    total: int | None = None,
    unit: str = "it",
    initial: int = 0,
    leave: bool = True,
) -> Any:
    """A tqdm bar on a terminal; otherwise an object with the same `update`, `set_postfix`,
    `set_postfix_str` and `close` that logs a summary line when done.

    leave=False marks an inner loop (a validation pass inside an epoch): on a terminal its
    bar disappears when done; in a log it writes nothing, the outer loop's line says enough.
    """
    chosen = mode()
    if chosen == "bar":
        from tqdm import tqdm

        return tqdm(
            iterable, desc=desc, total=total, unit=unit, initial=initial, leave=leave,
            dynamic_ncols=True,
        )  # fmt: skip
    bar = _Lines(iterable, desc, total, unit, quiet=chosen == "off" or not leave)
    bar.n = bar.initial = initial
    return bar


def close_all() -> None:
    """End every terminal bar, so that a message starts on its own line."""
    if "tqdm" not in sys.modules:
        return
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


__all__ = ["close_all", "mode", "progress"]
