"""Classification of the registry (seed 003, Section 5.3, Algorithm 7).

Find the fewest registry vectors whose membership bits together cover every
object (Eq. 29), and among those the set whose weakest grasp is best
(Algorithm 7, steps 5-6: ``argmax_j min_Q(H_j)``).

Only the membership *pattern* of an entry matters for covering, and for the
max-min tie-break the best-quality entry of each pattern dominates the others,
so the search runs over at most ``2^q - 1`` patterns.  Exact search
(Algorithm 7's sigma = 1, 2, ... levels) is a breadth-first dynamic programme
over the ``2^q`` object subsets: level sigma keeps, for every subset, the best
weakest-quality of sigma patterns whose union is that subset.  It is exact
because ``min`` is monotone (an optimal sigma-cover ends with some pattern
``p`` joined to an optimal cover of the rest).  For many objects (``q`` above
``exact_max_q``) the classic greedy set cover is used (most newly covered
objects first, ties to the higher quality).

Host code (numpy).
"""

from __future__ import annotations

from typing import NamedTuple, Tuple

import numpy as np

# Exact classification up to this many objects: the programme touches
# 2^q subsets times the number of distinct patterns per level.
EXACT_MAX_Q = 10


class Cover(NamedTuple):
    """Result of :func:`classify`.

    Attributes:
      entries: (sigma,) registry rows chosen, best quality first.
      assignment: (q,) the chosen row that grasps each object (the one with
        the highest quality on it, as Section 5.3 resolves overlaps), -1 for
        objects no registry vector covers.
      uncovered: objects no registry vector covers.
      exact: whether the exact search was used.
      min_quality: the cover's weakest entry quality (-inf if empty).
    """

    entries: np.ndarray
    assignment: np.ndarray
    uncovered: Tuple[int, ...]
    exact: bool
    min_quality: float


def _codes(members: np.ndarray) -> np.ndarray:
    q = members.shape[1]
    weights = (1 << np.arange(q, dtype=np.int64))
    return members.astype(np.int64) @ weights


def _best_per_pattern(codes, quality):
    """Best-quality entry per distinct non-empty pattern (ties: lowest row)."""
    keep = codes > 0
    rows = np.nonzero(keep)[0]
    if len(rows) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    order = np.lexsort((rows, -quality[rows], codes[rows]))
    r = rows[order]
    c = codes[r]
    first = np.ones(len(r), bool)
    first[1:] = c[1:] != c[:-1]
    return c[first], r[first], quality[r[first]]


def classify(members, entry_quality, object_quality=None, *, exact_max_q: int = EXACT_MAX_Q
             ) -> Cover:
    """Algorithm 7: a minimum cover of the objects by registry vectors.

    Args:
      members: (S, q) bool membership bits of the registry.
      entry_quality: (S,) quality of each entry (its weakest object).
      object_quality: optional (S, q) per-object qualities, used to assign each
        object to the best chosen entry; default: ``entry_quality``.
      exact_max_q: largest q solved exactly; greedy above.
    Returns:
      :class:`Cover`.  Objects no entry covers are reported in ``uncovered``
      and the rest are covered minimally.
    """
    members = np.asarray(members, bool)
    if members.ndim != 2:
        raise ValueError(f"members must be (S, q) bool, got shape {members.shape}")
    S, q = members.shape
    quality = np.asarray(entry_quality, np.float64).reshape(S)
    coverable = members.any(axis=0) if S else np.zeros(q, bool)
    uncovered = tuple(int(r) for r in np.nonzero(~coverable)[0])
    target = int(_codes(coverable[None])[0]) if q else 0
    codes, rows, pq = _best_per_pattern(_codes(members), quality) if S else (
        np.zeros(0, np.int64),) * 2 + (np.zeros(0),)
    exact = q <= exact_max_q
    if target == 0:
        chosen = np.zeros(0, np.int64)
    elif exact:
        chosen = _exact(codes, rows, pq, q, target)
    else:
        chosen = _greedy(codes, rows, pq, target)
    chosen = chosen[np.argsort(-quality[chosen], kind="stable")]
    oq = quality[:, None] * members if object_quality is None else np.asarray(object_quality)
    assignment = np.full(q, -1, np.int64)
    for r in range(q):
        have = chosen[members[chosen, r]]
        if len(have):
            assignment[r] = have[np.argmax(oq[have, r])]
    mq = float(quality[chosen].min()) if len(chosen) else float("-inf")
    return Cover(chosen, assignment, uncovered, exact, mq)


def _exact(codes, rows, pq, q, target):
    size = 1 << q
    neg = -np.inf
    best = np.full(size, neg)
    reach = np.zeros(size, bool)
    best[codes] = np.maximum(best[codes], pq)
    reach[codes] = True
    back = [{int(c): (-1, int(i)) for i, c in enumerate(codes)}]  # mask -> (prev mask, pattern)
    while not reach[target]:
        new = np.full(size, neg)
        new_reach = np.zeros(size, bool)
        prev_mask = np.full(size, -1, np.int64)
        pat = np.full(size, -1, np.int64)
        src = np.nonzero(reach)[0]
        for pi, (c, qv) in enumerate(zip(codes.tolist(), pq.tolist())):
            tgt = src | c
            val = np.minimum(best[src], qv)
            better = (~new_reach[tgt]) | (val > new[tgt])
            # Several sources can map to one target: resolve by sorting.
            t, v, s = tgt[better], val[better], src[better]
            if len(t) == 0:
                continue
            o = np.lexsort((-v, t))
            t, v, s = t[o], v[o], s[o]
            first = np.ones(len(t), bool)
            first[1:] = t[1:] != t[:-1]
            t, v, s = t[first], v[first], s[first]
            upd = (~new_reach[t]) | (v > new[t])
            t, v, s = t[upd], v[upd], s[upd]
            new[t] = v
            new_reach[t] = True
            prev_mask[t] = s
            pat[t] = pi
        if not np.any(new_reach & ~reach) and not new_reach[target]:
            # No progress possible (cannot happen when target is coverable).
            raise RuntimeError("classification made no progress")
        back.append({int(m): (int(prev_mask[m]), int(pat[m])) for m in np.nonzero(new_reach)[0]})
        best, reach = new, new_reach
    # Walk back from the target.
    out = []
    m = target
    for lvl in range(len(back) - 1, -1, -1):
        pm, pi = back[lvl][m]
        out.append(int(rows[pi]))
        m = pm
        if lvl == 0:
            break
    return np.array(out, np.int64)


def _greedy(codes, rows, pq, target):
    uncovered = target
    out = []
    codes_l = codes.tolist()
    while uncovered:
        gain = np.array([bin(c & uncovered).count("1") for c in codes_l])
        g = gain.max()
        if g == 0:
            break
        cand = np.nonzero(gain == g)[0]
        pick = cand[np.argmax(pq[cand])]
        out.append(int(rows[pick]))
        uncovered &= ~int(codes[pick])
    return np.array(out, np.int64)
