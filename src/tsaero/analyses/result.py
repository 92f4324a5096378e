"""What every analysis returns: `Result` (converged, history, summary, the solution) and its comparison table."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..cases import Case, get_case
from ..io.results import log_appender


@dataclass
class Result:
    """An analysis' outcome. ``summary`` is what summary.json holds; ``comparison`` rows put our numbers beside
    the thesis's; ``solution`` is the converged state (for starting other analyses from it)."""

    summary: dict
    history: list = field(default_factory=list)
    solution: Any = None

    @property
    def converged(self) -> bool:
        return bool(self.summary.get("converged"))

    @property
    def message(self) -> str:
        return str(self.summary.get("message", ""))

    @property
    def comparison(self) -> list:
        return self.summary.get("comparison", [])

    def __getitem__(self, key):
        return self.summary[key]

    def table(self) -> str:
        """The comparison rows as an aligned text table (quantity, tsaero, thesis, difference, source)."""
        rows = [("quantity", "tsaero", "thesis", "diff", "thesis source")]
        for r in self.comparison:
            ours, ref = r["ours"], r["thesis"]
            diff = "" if ours is None or ref in (None, 0) else f"{100 * (ours - ref) / abs(ref):+.2f} %"
            rows.append((r["quantity"], _fmt(ours), _fmt(ref), diff, r.get("source", "")))
        widths = [max(len(row[k]) for row in rows) for k in range(5)]
        return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows)


def _fmt(v):
    return "—" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))


def compare(quantity: str, ours, thesis, source: str = "") -> dict:
    return dict(quantity=quantity, ours=None if ours is None else float(ours),
                thesis=None if thesis is None else float(thesis), source=source)


def resolve_case(case, need: str | None = None) -> Case:
    """A `Case`, a built-in case's name or a TOML path, checked to carry a forced motion or a section."""
    if isinstance(case, Case):
        if need is not None:
            case.require(need)
        return case
    return get_case(case, need)


def progress_printer(progress, log_path=None):
    """A progress callback from True (print to stderr with rich), a callable, or None/False (silent); with
    `log_path`, every message is also appended, time-stamped, to that file as it comes (so an interrupted or
    still-running sweep shows in its checkpoint folder how far it got, Newton step by Newton step)."""
    if progress is True:
        from rich.console import Console

        console = Console(stderr=True)
        show = lambda msg: console.print(msg, highlight=False, markup=False)  # noqa: E731
    else:
        show = progress or None
    if log_path is None:
        return show
    log = log_appender(log_path)

    def tee(msg):
        log(msg)
        if show is not None:
            show(msg)

    return tee
