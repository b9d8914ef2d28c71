"""The cProfile table the benchmark scripts print: the functions with the most own time, per profiled job."""

from __future__ import annotations

import cProfile
import pstats
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _where(file: str, line: int, name: str) -> str:
    """``path:line(name)``, the path relative to the repository or to site-packages; built-ins by name."""
    if not line:
        return name
    path = Path(file).resolve()
    short = str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else file.split("site-packages/")[-1]
    return f"{short}:{line}({name})"


def print_profile_table(profile: cProfile.Profile, per: int, *, top: int = 15, unit: str = "frame") -> None:
    """The ``top`` functions of ``profile`` by own time: calls, own and cumulative ms per ``unit`` (``per`` of them ran)."""
    stats = pstats.Stats(profile).stats  # {(file, line, name): (primitive calls, calls, tottime, cumtime, callers)}
    print(f"| function | calls per {unit} | own ms per {unit} | cumulative ms per {unit} |")
    print("|---|---|---|---|")
    for (file, line, name), (_, calls, tottime, cumtime, _) in sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]:
        print(f"| `{_where(file, line, name)}` | {calls / per:.1f} | {1e3 * tottime / per:.2f} | {1e3 * cumtime / per:.2f} |")
