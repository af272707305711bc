"""One benchmark figure: a median, its spread and the target it is held against.

Every ``handloop bench`` group reports figures of this shape
(``{"name", "value", "unit", "spread", "target", "met"}``, and ``note`` where the figure needs
one), so ``handloop bench all`` can print them side by side.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def figure(name: str, values: Sequence[float] | float, unit: str, target: float | str | None = None, *,
           higher_is_better: bool = False, met: bool | None = None, note: str | None = None) -> dict:
    """The median of ``values`` with spread = p95 - median (0 for a single value).

    ``met`` is decided from the target unless given: a target that is a sentence (it refers to
    something not measurable yet) is never met.
    """
    v = np.atleast_1d(np.asarray(values, float))
    med = float(np.median(v))
    spread = float(np.percentile(v, 95) - med) if len(v) > 1 else 0.0
    if met is None and isinstance(target, (int, float)):
        met = bool(med >= target) if higher_is_better else bool(med <= target)
    elif met is None and target is not None:
        met = False
    out = {"name": name, "value": round(med, 4), "unit": unit, "spread": round(spread, 4), "target": target, "met": met}
    if note:
        out["note"] = note
    return out
