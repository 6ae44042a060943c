"""Correlated observations: scalar groups stacked into one multi-component group.

Observations that are correlated — correlated distances, the components of a
weighted datum given with a full covariance matrix, mixed clusters — must be
whitened jointly. :func:`stack_groups` takes ``m`` scalar groups of ``n``
members each (any types: distances, angles, observed coordinates, ...) and
returns one group of ``n`` members with ``m`` components each: component ``j``
of member ``i`` is member ``i`` of ``parts[j]``, and member ``i`` has the
``m × m`` covariance ``covariance[i]``. The parts' models are evaluated as
they are (angular wrapping included); the stacked Jacobian of a part's
parameter block is zero outside that part's row.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..lsq import ObservationGroup


def stack_groups(parts: Sequence[ObservationGroup], covariance: np.ndarray, *, name: str,
                 ids: Sequence[str] | None = None,
                 components: Sequence[str] | None = None) -> ObservationGroup:
    """Scalar groups observed jointly, as one group with a full covariance.

    Parameters
    ----------
    parts : sequence of ObservationGroup
        ``m`` groups of ``n`` members with one component each.
    covariance : ndarray, shape (n, m, m)
        Joint covariance of each member's ``m`` observations, in the parts'
        units squared. Its diagonal replaces the parts' own variances.
    name : str
    ids : list of str, optional
        One label per member (default the first part's ids).
    components : list of str, optional
        One label per part (default the parts' component labels).

    Raises
    ------
    ValueError
        If a part has more than one component or the parts differ in size.
    """
    if not parts:
        raise ValueError(f"{name}: nothing to stack")
    n = parts[0].observed.shape[0]
    for p in parts:
        if p.observed.shape != (n, 1):
            raise ValueError(f"{name}: every part must have {n} members of one component, "
                             f"'{p.name}' has shape {p.observed.shape}")
    m = len(parts)
    uses: list[tuple[str, np.ndarray]] = []
    spans: list[tuple[int, int]] = []
    for p in parts:
        start = len(uses)
        uses.extend(p.uses)
        spans.append((start, len(uses)))
    models = [p.model for p in parts]

    def model(*gathered: np.ndarray):
        pred = np.empty((n, m))
        jacs: list[np.ndarray] = [np.empty(0)] * len(uses)
        for j, (f, (a, b)) in enumerate(zip(models, spans)):
            pj, jj = f(*gathered[a:b])
            pred[:, j] = np.asarray(pj, dtype=float).reshape(n)
            for u, J in zip(range(a, b), jj):
                J = np.asarray(J, dtype=float).reshape(n, 1, -1)
                full = np.zeros((n, m, J.shape[2]))
                full[:, j, :] = J[:, 0, :]
                jacs[u] = full
        return pred, jacs

    observed = np.hstack([p.observed for p in parts])
    labels = list(ids) if ids is not None else list(parts[0].ids)
    comps = tuple(components) if components is not None else tuple(p.components[0] for p in parts)
    return ObservationGroup(name, observed, np.asarray(covariance, dtype=float).reshape(n, m, m), uses, model,
                            labels, comps)
