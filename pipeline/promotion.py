"""The champion/challenger rule of scheduled retraining: promote unless clearly worse."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping


@dataclass(frozen=True)
class Decision:
    """Whether to move ``champion`` to the challenger, and why."""

    promote: bool
    reason: str
    challenger: float
    champion: float | None


def decide(challenger: Mapping[str, Any], champion: Mapping[str, Any] | None, metric: str,
           margin: float) -> Decision:
    """Promote unless the challenger's ``metric`` is below the champion's minus ``margin``.

    Both metric sets must come from the same benchmark split; a NaN or missing
    challenger metric never promotes.
    """
    c = float(challenger.get(metric, math.nan))
    if not math.isfinite(c):
        return Decision(False, f"challenger {metric} is not finite ({c})", c, None)
    if champion is None:
        return Decision(True, "no champion yet", c, None)
    k = float(champion.get(metric, math.nan))
    if not math.isfinite(k):
        return Decision(True, f"champion {metric} is not finite on the benchmark split", c, k)
    if c >= k - margin:
        return Decision(True, f"challenger {metric} {c:.4f} >= champion {k:.4f} - margin {margin:g}", c, k)
    return Decision(False, f"challenger {metric} {c:.4f} < champion {k:.4f} - margin {margin:g}", c, k)
