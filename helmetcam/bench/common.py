"""Shared pieces of the ``helmetcam bench`` commands: target rows, the printed table, the JSON file."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from ..io import atomic_write_text, json_text


@dataclass(frozen=True)
class Check:
    """One measured number against its target: ``ok`` is True when the target is met."""

    case: str
    metric: str
    target: str
    measured: float
    unit: str
    ok: bool


def table_text(title: str, checks: list[Check]) -> str:
    """A fixed-width table of checks, with a closing pass count."""
    w_case = max([len(c.case) for c in checks] + [4])
    w_metric = max([len(c.metric) for c in checks] + [6])
    lines = [title, f"{'case':<{w_case}}  {'metric':<{w_metric}}  {'target':>14}  {'measured':>12}  result"]
    for c in checks:
        lines.append(f"{c.case:<{w_case}}  {c.metric:<{w_metric}}  {c.target:>14}  "
                     f"{c.measured:>12.4g} {c.unit:<4}  {'PASS' if c.ok else 'FAIL'}")
    n_ok = sum(c.ok for c in checks)
    lines.append(f"{n_ok} of {len(checks)} targets met")
    return "\n".join(lines)


def finish(name: str, out_dir: Path, checks: list[Check], extra: dict | None = None, quiet: bool = False) -> dict:
    """Print the table, write ``out_dir/<name>.json``, return the result dict."""
    result = {"bench": name, "checks": [asdict(c) for c in checks], "all_met": all(c.ok for c in checks),
              **(extra or {})}
    if not quiet:
        print(table_text(f"helmetcam bench {name}", checks))
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(out_dir) / f"{name}.json", json_text(result))
    return result
