"""The reference error-energy front by the epsilon-constraint method (``ikbench optimize --front``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ikbench.optimize.search import Optimum
from ikbench.optimize.transcription import Transcription, refine

if TYPE_CHECKING:
    from ikbench.robot import AnyArm

FRONT_EPSILONS = tuple(10.0 ** np.arange(-8.0, 0.5, 1.0))  # m^2: e bounds of the reference front


def reference_front(
    arm: AnyArm, optimum: Optimum, epsilons: tuple[float, ...] = FRONT_EPSILONS
) -> list[dict[str, float]]:
    """Least energy subject to e <= epsilon, for each epsilon.

    Each epsilon, from the smallest, starts from the previous one's result (the first from
    the exact-reach optimum, feasible for all); returns ``{"epsilon", "error", "energy"}`` for each.
    """
    tr = Transcription(arm, optimum.problem)
    samples = optimum.samples
    out: list[dict[str, float]] = []
    for epsilon in (float(e) for e in sorted(epsilons)):
        result = refine(tr, samples, epsilon=epsilon)
        error = float(tr.error(result.samples))
        if error <= epsilon * (1 + 1e-6) and result.energy <= (out[-1]["energy"] if out else np.inf) + 1e-9:
            samples = result.samples
            out.append({"epsilon": epsilon, "error": error, "energy": result.energy})
        else:  # did not improve on the tighter bound's point, which is feasible here too
            previous = out[-1] if out else {"error": optimum.error, "energy": optimum.energy}
            out.append({"epsilon": epsilon, "error": previous["error"], "energy": previous["energy"]})
    return out
